# The client library (blush_client.h) and blush-client.
set(CLIENT_LIB_SOURCES
  src/client.c src/clock.c src/connection.c src/errors.c src/frames.c src/handshake.c src/reconnect.c
  src/recording.c src/requests.c src/rigs.c src/seqstats.c src/streams.c src/take.c src/timeline.c)
blush_check_sources(src ${CLIENT_LIB_SOURCES})
add_library(blush_client STATIC ${CLIENT_LIB_SOURCES})
target_include_directories(blush_client PUBLIC include PRIVATE src)
target_link_libraries(blush_client PUBLIC take wire rig_text PkgConfig::LIBUV PkgConfig::ZLIB Threads::Threads m)

set(CLIENT_CLI_SOURCES
  cli/cmd_basic.c cli/cmd_livelink.c cli/cmd_loadtest.c cli/cmd_play.c cli/cmd_record.c
  cli/cmd_upload.c cli/cmd_watch.c cli/main.c cli/watch_writer.c)
blush_check_sources(cli ${CLIENT_CLI_SOURCES})
add_executable(blush-client ${CLIENT_CLI_SOURCES})
# rig for writing saved frames (EXR, PNG).
target_link_libraries(blush-client PRIVATE blush_client rig PkgConfig::PNG)
