# blushd. Everything but main() goes into the library srv so tests can link
# it. The list is explicit: a file missing here is a build error, not a
# silently smaller server. Layers and what each file may include:
# docs/ARCHITECTURE.md, checked by tests/integration/test_server_layers.sh.
set(SRV_SOURCES
  net.c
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
  frame_work.c
  frame_send.c
  rigs.c
  emotion.c
  livelink.c
  busmsg.c
  bus.c
  session.c
  metrics.c
  server.c)
blush_check_sources(. ${SRV_SOURCES} main.c)
add_library(srv STATIC ${SRV_SOURCES})
target_include_directories(srv PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(srv PUBLIC rig wire PkgConfig::LIBUV PkgConfig::PNG PkgConfig::TURBOJPEG PkgConfig::NATS Threads::Threads m)
# The renderer is always built (the configure fails without EGL/GL).
target_link_libraries(srv PUBLIC rnd)

add_executable(blushd main.c)
target_link_libraries(blushd PRIVATE srv)
