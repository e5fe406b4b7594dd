# Live Link Face takes (take.h): the one parser of the app's recorded CSV,
# for the renderer (face/, `blush render --curves`) and the client
# (`blush-client play`). Depends on arkit/ alone, so that both may use it.
set(TAKE_SOURCES src/take.c)
blush_check_sources(src ${TAKE_SOURCES})
add_library(take STATIC ${TAKE_SOURCES})
target_include_directories(take PUBLIC include)
target_link_libraries(take PUBLIC arkit PRIVATE m)
