# The codecs (wire.h): the v1 wire protocol and Live Link Face packets;
# bytes in, bytes out, no I/O.
set(WIRE_SOURCES src/livelink.c src/wire.c)
blush_check_sources(src ${WIRE_SOURCES})
add_library(wire STATIC ${WIRE_SOURCES})
target_include_directories(wire PUBLIC include PRIVATE src)
