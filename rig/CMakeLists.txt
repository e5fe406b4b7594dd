# The appearance model (rig.h): maps and OpenEXR files, local statistics,
# subjects, evaluation, transfer, the worker pool. C only; FFTW for the
# local statistics' convolutions.
# rig_text: the error helpers and the reading of weights as text, which
# the client library shares without the rest (rig.h "text of weights").
set(RIG_TEXT_SOURCES src/errors.c src/text.c)
add_library(rig_text STATIC ${RIG_TEXT_SOURCES})
target_include_directories(rig_text PUBLIC include)
target_link_libraries(rig_text PUBLIC m)
set(RIG_SOURCES
  src/camera.c src/data_dir.c src/eval.c src/exr.c src/hemo_colour.c src/infer.c src/map.c src/png.c src/pool.c
  src/resample.c src/state.c src/stats.c src/subject.c src/transfer.c)
blush_check_sources(src ${RIG_SOURCES} ${RIG_TEXT_SOURCES})
add_library(rig STATIC ${RIG_SOURCES})
target_include_directories(rig PUBLIC include PRIVATE src)
target_link_libraries(rig PUBLIC rig_text OpenEXR::OpenEXRCore PkgConfig::PNG PkgConfig::FFTW Threads::Threads m)
