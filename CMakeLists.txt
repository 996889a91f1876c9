cmake_minimum_required(VERSION 3.25)
project(dilute VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
add_compile_options(-Wall -Wextra -Wno-missing-field-initializers)

option(DILUTE_BUILD_TESTS "Build the GoogleTest suite" ON)
option(DILUTE_BUILD_BENCH "Build the benchmarks" ON)
option(DILUTE_BUILD_APP "Build the dilute command" ON)
# ASan + UBSan over everything this project compiles (CI runs the whole suite this way).
option(DILUTE_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
# libFuzzer targets for the scene parser and the image loader (needs clang; tests/fuzz/).
option(DILUTE_BUILD_FUZZERS "Build the libFuzzer targets (clang)" OFF)
if(DILUTE_SANITIZE OR DILUTE_BUILD_FUZZERS)
  # Any UB is fatal (no recovery), so a test cannot pass over it.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
# The sanitized build compiles the front ends (app/, tests/, bench/) at -O1: their run time is
# the library's and the shaders', and -O3 under ASan + UBSan tripled their compile (cli_test.cpp
# 129 s against 38 s), most of the CI's build. The library keeps the build type's flags.
if(DILUTE_SANITIZE)
  set(DILUTE_FRONT_END_OPTIONS -O1)
endif()
if(DILUTE_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "DILUTE_BUILD_FUZZERS needs clang (cmake -DCMAKE_CXX_COMPILER=clang++)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)  # coverage for the parsers the fuzzers drive
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_SOURCE_DIR}/cmake)
include(DiluteShaders)

find_package(Vulkan REQUIRED)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(OpenEXR REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(fmt REQUIRED)
find_package(Threads REQUIRED)

add_subdirectory(shaders)
add_subdirectory(host)
add_subdirectory(fit)
if(DILUTE_BUILD_APP)
  add_subdirectory(app)
endif()

if(DILUTE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(DILUTE_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(DILUTE_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
