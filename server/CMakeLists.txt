# blushd. Everything but main() goes into the library srv so tests can link
# it. The list is explicit: a file missing here is a build error, not a
# silently smaller server. Layers and what each file may include:
# docs/ARCHITECTURE.md, checked by tests/integration/test_server_layers.sh.
set(SRV_SOURCES
  net.c
  counters.c
  latency.c
  deadline.c
  srv_limits.c
  tokens.c
  encode.c
  jobs.c
  subjects.c
  conn.c
  conn_ws.c
  http.c
  assets.c
  frame_work.c
  frame_send.c
  rigs.c
  emotion.c
  llcurves.c
  livelink.c
  busmsg.c
  bus.c
  session.c
  metrics.c
  server.c)
blush_check_sources(. ${SRV_SOURCES} main.c)
add_library(srv STATIC ${SRV_SOURCES})
# blush_build_info on /metrics names the commit the build was configured
# from; outside a git tree (a release tarball) it says "unknown". Only
# metrics.c gets it, so a new commit recompiles one file.
set(BLUSH_GIT_COMMIT unknown)
find_package(Git QUIET)
if(GIT_FOUND)
  execute_process(COMMAND ${GIT_EXECUTABLE} rev-parse --short=12 HEAD
                  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR} OUTPUT_VARIABLE blush_commit
                  RESULT_VARIABLE blush_commit_rc OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  if(blush_commit_rc EQUAL 0 AND blush_commit MATCHES "^[0-9a-f]+$")
    set(BLUSH_GIT_COMMIT ${blush_commit})
  endif()
endif()
set_source_files_properties(metrics.c PROPERTIES COMPILE_DEFINITIONS "BLUSH_GIT_COMMIT=\"${BLUSH_GIT_COMMIT}\"")
target_include_directories(srv PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(srv PUBLIC rig face wire PkgConfig::LIBUV PkgConfig::PNG PkgConfig::TURBOJPEG PkgConfig::NATS Threads::Threads m)
# The renderer is always built (the configure fails without EGL/GL).
target_link_libraries(srv PUBLIC rnd)

add_executable(blushd main.c)
target_link_libraries(blushd PRIVATE srv)
