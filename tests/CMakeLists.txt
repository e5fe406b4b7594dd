# Every tests/<label>/test_*.c is one test program (a runner over its own
# list of cases), registered with ctest under <label>. Shell tests
# (test_*.sh) get the build's bin/ folder as $1 and the source root as $2.
# Every test is listed here with the libraries it uses. A test program is
# one runner over its own list of cases (testlib); shell tests get the
# build's bin/ folder as $1 and the source root as $2. Labels: unit,
# integration, hostile (black-box abuse of blushd), gl (needs EGL/GL; on
# llvmpipe without a GPU), fuzz-replay; smoke runs of benchmarks also carry
# "benchmark", which the sanitizer pass skips.
add_library(testlib STATIC testlib/test.c)
target_include_directories(testlib PUBLIC testlib)
target_link_libraries(testlib PUBLIC rig)

set(BLUSH_TEST_ENV "BLUSH_SOURCE_DIR=${CMAKE_SOURCE_DIR};BLUSH_BIN_DIR=${CMAKE_BINARY_DIR}/bin;LSAN_OPTIONS=suppressions=${CMAKE_SOURCE_DIR}/tests/lsan.supp")
set(BLUSH_REGISTERED_TESTS "")

function(blush_c_test label name)
  add_executable(${name} ${label}/${name}.c)
  target_link_libraries(${name} PRIVATE testlib ${ARGN} Threads::Threads m)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES LABELS ${label} TIMEOUT 600 ENVIRONMENT "${BLUSH_TEST_ENV}")
  set(BLUSH_REGISTERED_TESTS ${BLUSH_REGISTERED_TESTS} ${label}/${name}.c PARENT_SCOPE)
endfunction()

function(blush_sh_test label name)
  add_test(NAME ${name} COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/${label}/${name}.sh ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})
  set(labels ${label})
  if(name MATCHES "^test_bench_")
    list(APPEND labels benchmark)
  endif()
  set_tests_properties(${name} PROPERTIES LABELS "${labels}" TIMEOUT 900
    ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_SOURCE_DIR}/tests/lsan.supp")
  set(BLUSH_REGISTERED_TESTS ${BLUSH_REGISTERED_TESTS} ${label}/${name}.sh PARENT_SCOPE)
endfunction()

# unit: one module at a time.
blush_c_test(unit test_chart cli)
blush_c_test(unit test_client blush_client wire)
blush_c_test(unit test_client_seqstats blush_client)
blush_c_test(unit test_draw_mesh face)
blush_c_test(unit test_hemo_colour wire rig)
blush_c_test(unit test_infer blushsynth rig)
blush_c_test(unit test_livelink_units srv blush_client wire rnd)
blush_c_test(unit test_mesh face)
blush_c_test(unit test_rig_io blushref rig)
blush_c_test(unit test_rig_model blushref rig)
blush_c_test(unit test_rig_stats blushref rig)
blush_c_test(unit test_rig_stress cli)
blush_c_test(unit test_skin skin)
blush_c_test(unit test_skin_mc blushref skin)
blush_c_test(unit test_skin_unmix blushref skin)
blush_c_test(unit test_synth blushsynth face)
blush_c_test(unit test_take take face blush_client)
blush_c_test(unit test_timeline blush_client rig)
blush_c_test(unit test_wire wire)
blush_c_test(unit test_ws_codec wire)
# wire.js against the C codec's message table (printed by wire_layout_json).
add_executable(wire_layout_json web/wire_layout_json.c)
target_link_libraries(wire_layout_json PRIVATE wire)
set_target_properties(wire_layout_json PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
blush_sh_test(unit test_wire_js)
# gl: the renderer.
blush_c_test(gl test_capture_roundtrip cli)
blush_c_test(gl test_render_cli cli)
blush_c_test(gl test_render_face rnd)
blush_c_test(gl test_render_look cli)
blush_c_test(gl test_render_uv rnd)
# integration: programs and servers as black boxes.
blush_c_test(integration test_capture_errors rig PkgConfig::TURBOJPEG PkgConfig::ZLIB)
blush_c_test(integration test_capture_example rig)
blush_c_test(integration test_cli_rig blushref skin)
blush_c_test(integration test_client_e2e blush_client rig)
blush_c_test(integration test_client_discard blush_client)
blush_c_test(integration test_client_set blush_client)
blush_c_test(integration test_client_upload blush_client wire rig)
blush_c_test(integration test_deploy_upload_fault wire rig)
blush_c_test(integration test_livelink_server blush_client wire rig)
blush_c_test(integration test_server wire skin rig)
blush_c_test(integration test_server_latency wire skin rig)
blush_c_test(integration test_server_ops wire rig)
blush_c_test(unit test_server_limits srv)
blush_c_test(unit test_server_timing srv)
blush_c_test(unit test_server_net srv)
blush_c_test(unit test_server_subjects srv)
blush_c_test(integration test_ws srv wire rig)
blush_c_test(integration test_web_assets srv wire rig rnd)
# --bus against a real nats-server the test starts (JetStream in a temporary folder).
blush_c_test(integration test_bus srv wire rig)
blush_c_test(hostile test_hostile srv wire rig)
# Every case starts its own blushd with --http, which prepares the render
# assets first (seconds under ASan): 133 cases ran 540 s in CI under ASan.
set_tests_properties(test_hostile PROPERTIES TIMEOUT 1500)
foreach(sh test_bench_pareto test_bench_skin_holdout test_bench_unmix test_unmix_betam test_cli_messages test_client_demo test_client_livelink test_client_loadtest test_client_tokens
           test_deploy_haproxy test_deploy_manifests test_docs_links test_install test_module_deps test_server_layers test_previews
           test_watch_out test_web_viewer test_web_render test_loadtest_stages)
  blush_sh_test(integration ${sh})
endforeach()
# The set-up scripts, the docs check's own rules and the tool's file names.
foreach(sh test_deploy_check_image test_docs_links_rules test_demo_scripts test_demo_capture test_cli_files)
  blush_sh_test(integration ${sh})
endforeach()

# A test file on disk that is not registered above is a configure error.
file(GLOB on_disk RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}
     ${CMAKE_CURRENT_SOURCE_DIR}/*/test_*.c ${CMAKE_CURRENT_SOURCE_DIR}/*/test_*.sh)
foreach(f ${on_disk})
  list(FIND BLUSH_REGISTERED_TESTS ${f} i)
  if(i LESS 0)
    message(FATAL_ERROR "tests/${f} is not registered in tests/CMakeLists.txt")
  endif()
endforeach()

# Fuzz targets: tests/fuzz/fuzz_*.c each define LLVMFuzzerTestOneInput.
# Normally built as replay programs over tests/fuzz/corpus/<name>/;
# with BLUSH_FUZZ and clang, as libFuzzer binaries.
add_custom_target(fuzz_targets)
function(blush_fuzz name)
  if(BLUSH_FUZZ)
    add_executable(${name} fuzz/${name}.c)
    target_compile_options(${name} PRIVATE -fsanitize=fuzzer)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(${name} fuzz/${name}.c fuzz/replay_main.c)
  endif()
  target_link_libraries(${name} PRIVATE ${ARGN} Threads::Threads m)
  add_dependencies(fuzz_targets ${name})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  if(NOT BLUSH_FUZZ)
    add_test(NAME ${name}_replay COMMAND ${name} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus/${name})
    set_tests_properties(${name}_replay PROPERTIES LABELS fuzz-replay TIMEOUT 300)
  endif()
endfunction()
blush_fuzz(fuzz_livelink blush_client wire)
blush_fuzz(fuzz_subject rig)
blush_fuzz(fuzz_timeline blush_client)
blush_fuzz(fuzz_wire wire)
# The bus decoder alone (server/busmsg.c needs wire and rig.h): the server
# library is not built by the fuzzing compiler.
blush_fuzz(fuzz_bus wire rig)
target_sources(fuzz_bus PRIVATE ${CMAKE_SOURCE_DIR}/server/busmsg.c)
target_include_directories(fuzz_bus PRIVATE ${CMAKE_SOURCE_DIR}/server)
file(GLOB fuzz_on_disk RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/fuzz ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/fuzz_*.c)
foreach(f ${fuzz_on_disk})
  get_filename_component(n ${f} NAME_WE)
  if(NOT TARGET ${n})
    message(FATAL_ERROR "tests/fuzz/${f} is not registered in tests/CMakeLists.txt")
  endif()
endforeach()
