# tools/: the offline `blush` command (blush/), its benchmarks with their
# OpenCV references (bench/), the synthetic-subject generator (synth/) and
# the reference implementations tests compare against (ref/).

# Slow, simple references of the model and the skin optics (tests, benches).
add_library(blushref STATIC ref/rigref.c ref/skin_mc.c ref/skin_unmix_ref.c)
blush_check_sources(ref ref/rigref.c ref/skin_mc.c ref/skin_unmix_ref.c)
target_include_directories(blushref PUBLIC ref)
target_link_libraries(blushref PUBLIC skin rig m)

# Synthetic subjects laid out on the face's UV charts (no GL).
add_library(blushsynth STATIC synth/synth.c)
blush_check_sources(synth synth/synth.c)
target_include_directories(blushsynth PUBLIC synth)
target_link_libraries(blushsynth PUBLIC face skin rig Threads::Threads m)

# The commands and benchmarks as a library, so tests can run them in-process.
set(CLI_SOURCES
  blush/cli_albedo.c blush/cli_common.c blush/cli_look.c blush/cli_render.c
  blush/cli_capture.c blush/cli_capture_io.c blush/cli_infer.c blush/cli_render_curves.c blush/cli_skin.c
  blush/cli_subject.c blush/cli_synth.c blush/cv_capture.cpp blush/cv_chart.cpp blush/face_detect.cpp)
set(BENCH_SOURCES
  bench/cli_bench.c bench/cli_bench_capture.c bench/cli_bench_pareto.c bench/cli_bench_render.c bench/cli_bench_rig.c
  bench/cli_bench_skin.c bench/cli_bench_stress.c bench/cli_bench_unmix.c bench/pareto_maps.c bench/pareto_render.c
  bench/pareto_skin.c bench/pareto_svg.c bench/stress.c bench/cv_refs.cpp)
blush_check_sources(blush ${CLI_SOURCES} blush/blush_main.c)
blush_check_sources(bench ${BENCH_SOURCES})
add_library(cli STATIC ${CLI_SOURCES} ${BENCH_SOURCES})
# Debian 4.6's mcc/ccm.hpp has doc comments ending in a backslash; a pragma
# cannot silence that preprocessor warning.
set_source_files_properties(blush/cv_chart.cpp PROPERTIES COMPILE_OPTIONS -Wno-comment)
target_include_directories(cli PUBLIC blush bench PRIVATE ${OPENCV_INCLUDE_DIR})
target_link_libraries(cli PUBLIC blushsynth blushref rnd face skin rig PkgConfig::PNG PkgConfig::JSONC Threads::Threads m
                      PRIVATE ${OPENCV_mcc_LIB} ${OPENCV_CAPTURE_LIBS} ${OPENCV_LIBS} dlib::dlib)
add_executable(blush blush/blush_main.c)
target_link_libraries(blush PRIVATE cli)
