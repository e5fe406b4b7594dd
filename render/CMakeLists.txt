# The headless EGL/GL renderer (rnd.h): the only module that links EGL and GL.
set(RND_SOURCES
    src/camera.c src/egl.c src/export.c src/frame.c src/gl_util.c src/mesh_gpu.c src/readback.c src/renderer.c
    src/shaders.c src/subject_gpu.c src/targets.c src/uv_mode.c)
blush_check_sources(src ${RND_SOURCES})
# The GLSL sources, one copy for both hosts (blushd's EGL renderer and the
# web viewer, which fetches them from blushd): embedded into the library at
# build time as string constants (rnd_shader_files, rnd.h).
set(RND_SHADER_FILES
    blend.vert.glsl normals.vert.glsl face.vert.glsl chart.vert.glsl face.frag.glsl resolve.frag.glsl
    resolve_packed.frag.glsl quad.vert.glsl uv.frag.glsl sss.frag.glsl composite.frag.glsl)
set(RND_SHADER_DEPS "")
foreach(f ${RND_SHADER_FILES})
  list(APPEND RND_SHADER_DEPS ${CMAKE_CURRENT_SOURCE_DIR}/shaders/${f})
endforeach()
file(GLOB rnd_shaders_on_disk RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/shaders ${CMAKE_CURRENT_SOURCE_DIR}/shaders/*.glsl)
foreach(f ${rnd_shaders_on_disk})
  list(FIND RND_SHADER_FILES ${f} i)
  if(i LESS 0)
    message(FATAL_ERROR "render/shaders/${f} is not in RND_SHADER_FILES: add it to ${CMAKE_CURRENT_SOURCE_DIR}/CMakeLists.txt")
  endif()
endforeach()
string(REPLACE ";" "," RND_SHADER_LIST "${RND_SHADER_FILES}")
set(RND_SHADER_C ${CMAKE_CURRENT_BINARY_DIR}/rnd_shader_files.c)
add_custom_command(
  OUTPUT ${RND_SHADER_C}
  COMMAND ${CMAKE_COMMAND} -DSRC_DIR=${CMAKE_CURRENT_SOURCE_DIR}/shaders -DOUT=${RND_SHADER_C}
          -DFILES=${RND_SHADER_LIST} -P ${CMAKE_SOURCE_DIR}/cmake/BlushEmbedShaders.cmake
  DEPENDS ${RND_SHADER_DEPS} ${CMAKE_SOURCE_DIR}/cmake/BlushEmbedShaders.cmake
  COMMENT "Embedding render/shaders/*.glsl"
  VERBATIM)
add_library(rnd STATIC ${RND_SOURCES} ${RND_SHADER_C})
target_include_directories(rnd PUBLIC include PRIVATE src)
target_link_libraries(rnd PUBLIC face skin rig ${EGL_LIB} ${OPENGL_LIB} Threads::Threads ${CMAKE_DL_LIBS} m)
