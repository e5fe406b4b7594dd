# The headless EGL/GL renderer (rnd.h): the only module that links EGL and GL.
set(RND_SOURCES src/egl.c src/gl_util.c src/renderer.c src/shaders.c)
blush_check_sources(src ${RND_SOURCES})
add_library(rnd STATIC ${RND_SOURCES})
target_include_directories(rnd PUBLIC include PRIVATE src)
target_link_libraries(rnd PUBLIC face skin rig ${EGL_LIB} ${OPENGL_LIB} Threads::Threads ${CMAKE_DL_LIBS} m)
