cmake_minimum_required(VERSION 3.25)
project(deltavol VERSION 0.1.0 LANGUAGES CXX)

# Project-wide language level is set per target (cxx_std_20); no global flags here.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(DELTAVOL_BUILD_TESTS "Build the GoogleTest suite" ON)
option(DELTAVOL_BUILD_BENCH "Build the benchmarks in bench/" ON)

find_package(embree 3 REQUIRED)
find_package(TBB REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(nanoflann REQUIRED)

add_subdirectory(engine)
add_subdirectory(client)

if(DELTAVOL_BUILD_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
  add_subdirectory(tests)
endif()
if(DELTAVOL_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
