# Every tests/<label>/test_*.c is one test program (a runner over its own
# list of cases), registered with ctest under <label>. Shell tests
# (test_*.sh) get the build's bin/ folder as $1 and the source root as $2.
set(TEST_LIBS rig cli Threads::Threads m)
foreach(t wire srv blush_client rnd)
  if(TARGET ${t})
    list(APPEND TEST_LIBS ${t})
  endif()
endforeach()

add_library(testlib STATIC testlib/test.c)
target_include_directories(testlib PUBLIC testlib)
target_link_libraries(testlib PUBLIC rig)

# hostile: the battery of tests/hostile (black-box abuse of blushd).
foreach(label unit integration gpu hostile)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${label}/test_*.c)
  foreach(src ${srcs})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE testlib ${TEST_LIBS})
    set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
    add_test(NAME ${name} COMMAND ${name})
    set_tests_properties(${name} PROPERTIES LABELS ${label} TIMEOUT 600
      ENVIRONMENT "BLUSH_SOURCE_DIR=${CMAKE_SOURCE_DIR};BLUSH_BIN_DIR=${CMAKE_BINARY_DIR}/bin;LSAN_OPTIONS=suppressions=${CMAKE_SOURCE_DIR}/tests/lsan.supp")
  endforeach()
  file(GLOB shs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${label}/test_*.sh)
  foreach(sh ${shs})
    get_filename_component(name ${sh} NAME_WE)
    add_test(NAME ${name} COMMAND bash ${sh} ${CMAKE_BINARY_DIR}/bin ${CMAKE_SOURCE_DIR})
    # Smoke runs of benchmarks (test_bench_*) also carry the label
    # "benchmark": the sanitizer pass skips them, their code is covered there
    # by the unit tests and they would take minutes under ASan.
    set(labels ${label})
    if(name MATCHES "^test_bench_")
      list(APPEND labels benchmark)
    endif()
    set_tests_properties(${name} PROPERTIES LABELS "${labels}" TIMEOUT 900
      ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_SOURCE_DIR}/tests/lsan.supp")
  endforeach()
endforeach()

# Fuzz targets: tests/fuzz/fuzz_*.c each define LLVMFuzzerTestOneInput.
# Normally built as replay programs over tests/fuzz/corpus/<name>/;
# with BLUSH_FUZZ and clang, as libFuzzer binaries.
file(GLOB fuzzers CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/fuzz_*.c)
add_custom_target(fuzz_targets)
foreach(src ${fuzzers})
  get_filename_component(name ${src} NAME_WE)
  if(BLUSH_FUZZ)
    add_executable(${name} ${src})
    target_compile_options(${name} PRIVATE -fsanitize=fuzzer)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(${name} ${src} fuzz/replay_main.c)
  endif()
  target_link_libraries(${name} PRIVATE ${TEST_LIBS})
  add_dependencies(fuzz_targets ${name})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  if(NOT BLUSH_FUZZ)
    add_test(NAME ${name}_replay COMMAND ${name} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus/${name})
    set_tests_properties(${name}_replay PROPERTIES LABELS fuzz-replay TIMEOUT 300)
  endif()
endforeach()
