cmake_minimum_required(VERSION 3.25)
project(blush VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(BLUSH_WERROR "Treat warnings as errors (CI)" OFF)
option(BLUSH_SANITIZE "Build with ASan+UBSan" OFF)
option(BLUSH_TSAN "Build with TSan" OFF)
option(BLUSH_FUZZ "Build libFuzzer targets (needs clang)" OFF)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

add_compile_options(-Wall -Wextra -D_GNU_SOURCE)
if(BLUSH_WERROR)
  add_compile_options(-Werror)
endif()
if(CMAKE_BUILD_TYPE STREQUAL "Release")
  # Vectorisation of the evaluation loop matters; -O3 turns it on in GCC 12.
  add_compile_options(-O3)
endif()
if(BLUSH_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(BLUSH_FUZZ)
  # Coverage instrumentation everywhere; the fuzz targets add the libFuzzer
  # driver themselves (tests/CMakeLists.txt).
  if(NOT CMAKE_C_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "BLUSH_FUZZ needs clang: -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(BLUSH_TSAN)
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()

find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
find_package(OpenEXR 3 CONFIG REQUIRED)
pkg_check_modules(LIBUV REQUIRED IMPORTED_TARGET libuv)
# NATS with JetStream (blushd --bus): the C client, on its own threads
# (server/bus.h says why not through its libuv adapter).
pkg_check_modules(NATS REQUIRED IMPORTED_TARGET libnats)
pkg_check_modules(PNG REQUIRED IMPORTED_TARGET libpng)
pkg_check_modules(TURBOJPEG REQUIRED IMPORTED_TARGET libturbojpeg)
pkg_check_modules(JSONC REQUIRED IMPORTED_TARGET json-c)
pkg_check_modules(FFTW REQUIRED IMPORTED_TARGET fftw3)
# Live Link Face recordings (.gesichter) are gzip: the client reads them.
pkg_check_modules(ZLIB REQUIRED IMPORTED_TARGET zlib)

# OpenCV (the benchmarks' references in tools/bench only): the split Debian
# packages ship no CMake config, so find each module.
find_path(OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
foreach(m core imgproc)
  find_library(OPENCV_${m}_LIB opencv_${m} REQUIRED)
  list(APPEND OPENCV_LIBS ${OPENCV_${m}_LIB})
endforeach()
# Contrib's mcc (ColorChecker detection, colour correction) for `blush unmix
# --chart` only: linked into tools' cli library, nowhere else.
find_library(OPENCV_mcc_LIB opencv_mcc REQUIRED)
# `blush capture` / `blush infer` (tools/ only, never blushd): solvePnP for
# the camera start, VideoCapture (with imgcodecs for image sequences) for
# video, and dlib's face detector and 68-point shape predictor.
foreach(m calib3d videoio imgcodecs)
  find_library(OPENCV_${m}_LIB opencv_${m} REQUIRED)
  list(APPEND OPENCV_CAPTURE_LIBS ${OPENCV_${m}_LIB})
endforeach()
find_package(dlib REQUIRED)

add_compile_definitions(BLUSH_VERSION="${PROJECT_VERSION}"
                        BLUSH_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

enable_testing()

include(cmake/BlushSources.cmake)

# EGL/GL for render/, assimp for face/'s glTF reader: a missing one stops
# the configure (no product is silently left out).
find_library(EGL_LIB EGL REQUIRED)
find_library(OPENGL_LIB OpenGL REQUIRED)
find_library(ASSIMP_LIB assimp REQUIRED)

add_subdirectory(arkit)
add_subdirectory(take)
add_subdirectory(rig)
add_subdirectory(skin)
add_subdirectory(face)
add_subdirectory(protocol)
add_subdirectory(render)
add_subdirectory(client)
add_subdirectory(server)
add_subdirectory(tools)
add_subdirectory(tests)

include(cmake/BlushInstall.cmake)
