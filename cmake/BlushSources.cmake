# Source lists are written out in each folder's CMakeLists.txt. So that a
# new file can never be left out of a product without anyone noticing,
# blush_check_sources() compares a folder's files with the lists that name
# them and stops the configure on any file no list names.
function(blush_check_sources dir)
  set(listed ${ARGN})
  file(GLOB on_disk RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}
       ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*.c ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*.cpp)
  foreach(f ${on_disk})
    list(FIND listed ${f} i)
    if(i LESS 0)
      message(FATAL_ERROR "${CMAKE_CURRENT_SOURCE_DIR}/${f} is in no source list: add it to ${CMAKE_CURRENT_SOURCE_DIR}/CMakeLists.txt")
    endif()
  endforeach()
endfunction()
