# The offline CLI. Everything but main() is a library so tests can call the
# commands in-process.
file(GLOB CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.c)
list(FILTER CLI_SOURCES EXCLUDE REGEX ".*/blush_main\\.c$")
add_library(cli STATIC ${CLI_SOURCES})
target_include_directories(cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(cli PUBLIC rig PkgConfig::PNG PkgConfig::JSONC Threads::Threads m)
if(TARGET rnd)
  target_link_libraries(cli PUBLIC rnd)
  target_compile_definitions(cli PUBLIC BLUSH_HAVE_RND=1)
endif()
add_executable(blush blush_main.c)
target_link_libraries(blush PRIVATE cli)
