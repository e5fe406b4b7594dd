# The appearance model and skin optics. Sources are globbed so new files
# join the library on the next configure.
file(GLOB RIG_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.c)
add_library(rig STATIC ${RIG_SOURCES} src/cv_shim.cpp)
target_include_directories(rig PUBLIC include PRIVATE src ${OPENCV_INCLUDE_DIR})
target_link_libraries(rig PUBLIC OpenEXR::OpenEXRCore PkgConfig::PNG PkgConfig::FFTW Threads::Threads m ${OPENCV_LIBS})
