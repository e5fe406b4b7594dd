# The face-tracking vocabulary (arkit.h): the 61 Live Link Face curve names
# in packet order. No dependencies, so that protocol/ (the wire codec) and
# face/ (the mesh) share the one table.
set(ARKIT_SOURCES src/arkit.c)
blush_check_sources(src ${ARKIT_SOURCES})
add_library(arkit STATIC ${ARKIT_SOURCES})
target_include_directories(arkit PUBLIC include)
