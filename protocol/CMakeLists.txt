# The codecs: bytes in, bytes out, no I/O. One public header, include/wire.h
# (wire protocol v1, Live Link datagrams, WebSocket and HTTP request heads).
set(WIRE_SOURCES src/livelink.c src/wire.c src/wire_layout.c src/ws.c)
blush_check_sources(src ${WIRE_SOURCES})
add_library(wire STATIC ${WIRE_SOURCES})
target_include_directories(wire PUBLIC include PRIVATE src)
# The curve names are arkit's table (wire.h includes arkit.h).
target_link_libraries(wire PUBLIC arkit)
