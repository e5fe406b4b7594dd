# The appearance model (rig.h): maps and OpenEXR files, local statistics,
# subjects, evaluation, transfer, the worker pool. C only; FFTW for the
# local statistics' convolutions.
set(RIG_SOURCES
  src/camera.c src/data_dir.c src/errors.c src/eval.c src/exr.c src/hemo_colour.c src/infer.c src/map.c src/png.c src/pool.c
  src/resample.c src/state.c src/stats.c src/subject.c src/transfer.c)
blush_check_sources(src ${RIG_SOURCES})
add_library(rig STATIC ${RIG_SOURCES})
target_include_directories(rig PUBLIC include PRIVATE src)
target_link_libraries(rig PUBLIC OpenEXR::OpenEXRCore PkgConfig::PNG PkgConfig::FFTW Threads::Threads m)
