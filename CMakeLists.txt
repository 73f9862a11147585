cmake_minimum_required(VERSION 3.25)
project(deltavol VERSION 0.3.0 LANGUAGES CXX)

# Project-wide language level is set per target (cxx_std_20); no global flags here.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(DELTAVOL_BUILD_TESTS "Build the GoogleTest suite" ON)
option(DELTAVOL_BUILD_BENCH "Build the benchmarks in bench/" ON)
option(DELTAVOL_FUZZ "Build the libFuzzer targets in tests/fuzz (clang; scripts/fuzz.sh)" OFF)
option(DELTAVOL_WERROR "Treat compiler warnings as errors (CI builds: scripts/build.sh)" OFF)

# The project's own targets' warnings, in one place: -Wall -Wextra, and -Werror with
# DELTAVOL_WERROR (not for generated protobuf code or third-party headers).
function(deltavol_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra)
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    # GCC 12 warns falsely about "literal" + std::string&& at -O2 (GCC bug 105329).
    target_compile_options(${target} PRIVATE -Wno-restrict)
  endif()
  if(DELTAVOL_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

find_package(embree 3 REQUIRED)
find_package(TBB REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(nanoflann REQUIRED)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(PostgreSQL REQUIRED)
# lib3mf (lib3mf-dev 1.8, 3MF output) ships no CMake package; its pkg-config file adds -lzip
# (libzip-dev) that only a static link needs, so the shared library is imported directly.
find_package(prometheus-cpp CONFIG REQUIRED)  # prometheus-cpp-dev: deltavold's /metrics
find_package(civetweb CONFIG REQUIRED)  # libcivetweb-dev (+ civetweb): deltavold's queue page
find_package(PNG REQUIRED)  # libpng-dev: report.html's pictures
find_path(LIB3MF_INCLUDE_DIR Model/COM/NMR_DLLInterfaces.h PATH_SUFFIXES lib3mf REQUIRED)
find_library(LIB3MF_LIBRARY NAMES 3MF REQUIRED)
add_library(lib3mf::lib3mf UNKNOWN IMPORTED)
set_target_properties(lib3mf::lib3mf PROPERTIES IMPORTED_LOCATION "${LIB3MF_LIBRARY}"
                      INTERFACE_INCLUDE_DIRECTORIES "${LIB3MF_INCLUDE_DIR}")  # libpq (libpq-dev), the shared job store
find_package(OpenSSL REQUIRED)
find_package(CLI11 REQUIRED)  # libcli11-dev: the flags of deltavol and deltavold

add_subdirectory(engine)
add_subdirectory(proto)
add_subdirectory(server)
add_subdirectory(client)

if(DELTAVOL_BUILD_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
  add_subdirectory(tests)
endif()
if(DELTAVOL_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "DELTAVOL_FUZZ needs clang (libFuzzer): use scripts/fuzz.sh")
  endif()
  add_subdirectory(tests/fuzz)
endif()
if(DELTAVOL_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
