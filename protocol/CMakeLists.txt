# The codecs: bytes in, bytes out, no I/O. One public header, include/wire.h
# (wire protocol v1, Live Link datagrams, WebSocket and HTTP request heads).
add_library(wire STATIC
  src/wire.c
  src/livelink.c
  src/ws.c)
target_include_directories(wire PUBLIC include PRIVATE src)
