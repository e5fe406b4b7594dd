# The face (face.h): the glTF mesh and its blend shapes, UV rasterisation,
# eyes and mouth, the emotion table and ARKit curves. No GL: offline tools
# use it without EGL.
set(FACE_SOURCES src/arkit.c src/capture.c src/cues.c src/draw_mesh.c src/errors.c src/expressions.c src/mesh.c)
blush_check_sources(src ${FACE_SOURCES})
add_library(face STATIC ${FACE_SOURCES})
target_include_directories(face PUBLIC include PRIVATE src)
target_link_libraries(face PUBLIC rig arkit PRIVATE take ${ASSIMP_LIB} PkgConfig::JSONC m)
