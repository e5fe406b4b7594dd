# The skin colour model (skin.h): spectra and optical sets, the transport
# solver, colour, the lookup table and its cache, unmix (photographs too)
# and the fit to measured spectra. Depends on rig only.
set(SKIN_SOURCES
  src/cache.c src/colour.c src/data.c src/fit.c src/lut.c src/preview.c
  src/solver.c src/unmix.c)
blush_check_sources(src ${SKIN_SOURCES})
add_library(skin STATIC ${SKIN_SOURCES})
target_include_directories(skin PUBLIC include PRIVATE src)
# TurboJPEG reads JPEG photographs for unmix.
target_link_libraries(skin PUBLIC rig PRIVATE PkgConfig::TURBOJPEG PkgConfig::PNG m)
