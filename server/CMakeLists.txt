# blushd. Everything but main() goes into the library srv so tests can link
# it. The list is explicit: a file missing here is a build error, not a
# silently smaller server. Layers and what each file may include:
# docs/ARCHITECTURE.md, checked by tests/integration/test_server_layers.sh.
add_library(srv STATIC
  net.c
  srv_limits.c
  tokens.c
  encode.c
  jobs.c
  subjects.c
  frame_work.c
  rigs.c
  emotion.c
  livelink.c
  server.c
  http.c
  metrics.c
  session.c)
target_include_directories(srv PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(srv PUBLIC rig wire PkgConfig::LIBUV PkgConfig::PNG PkgConfig::TURBOJPEG Threads::Threads m)
# The renderer is always built (render/ fails configure without EGL/GL).
# BLUSH_HAVE_RND stays defined for code outside server/ that still tests it.
target_link_libraries(srv PUBLIC rnd)
target_compile_definitions(srv PUBLIC BLUSH_HAVE_RND=1)

add_executable(blushd main.c)
target_link_libraries(blushd PRIVATE srv)
