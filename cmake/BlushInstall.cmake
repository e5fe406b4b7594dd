# `cmake --install build --prefix P` lays out an installed tree:
#   P/bin/blush, blushd, blush-client
#   P/share/blush/{spectra,face,timelines,web}, emotion_map.csv   (data)
#   P/share/doc/blush/README.md, docs/                            (docs)
# The programs find P/share/blush from their own location
# (/proc/self/exe -> ../share/blush, rig_data_dir) or $BLUSH_DATA_DIR, so the
# tree works wherever it is copied. docs/FILES.md "Data files".
set(BLUSH_DATA_DEST share/blush)
install(TARGETS blush blushd blush-client RUNTIME DESTINATION bin)
install(DIRECTORY ${CMAKE_SOURCE_DIR}/data/spectra ${CMAKE_SOURCE_DIR}/data/face ${CMAKE_SOURCE_DIR}/data/timelines
        DESTINATION ${BLUSH_DATA_DEST})
install(FILES ${CMAKE_SOURCE_DIR}/data/emotion_map.csv DESTINATION ${BLUSH_DATA_DEST})
install(DIRECTORY ${CMAKE_SOURCE_DIR}/client/web/ DESTINATION ${BLUSH_DATA_DEST}/web
        FILES_MATCHING PATTERN "*.html" PATTERN "*.js" PATTERN "*.css")
install(FILES ${CMAKE_SOURCE_DIR}/README.md DESTINATION share/doc/blush)
install(DIRECTORY ${CMAKE_SOURCE_DIR}/docs/ DESTINATION share/doc/blush/docs)
