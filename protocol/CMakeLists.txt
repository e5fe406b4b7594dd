# The wire codec: bytes in, bytes out, no I/O.
file(GLOB WIRE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.c)
if(WIRE_SOURCES)
  add_library(wire STATIC ${WIRE_SOURCES})
  target_include_directories(wire PUBLIC include PRIVATE src)
endif()
