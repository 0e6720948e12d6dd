cmake_minimum_required(VERSION 3.22)
project(chambercal VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(CHAMBERCAL_BUILD_TESTS "Build the test suite" ON)
option(CHAMBERCAL_BUILD_BENCHMARKS "Build the benchmarks" ON)
option(CHAMBERCAL_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)

add_compile_options(-Wall -Wextra)
# GCC 12 reports false -Wrestrict positives inside libstdc++ string concatenation
# (GCC PR 105329); they are not in project code.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  add_compile_options(-Wno-restrict)
endif()
if(CHAMBERCAL_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(ZLIB REQUIRED)
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
find_package(OpenImageIO REQUIRED CONFIG)
# OpenImageIO 2.4 on Debian lists /usr/include/opencv4 although OpenCV is not
# installed; drop folders that do not exist.
foreach(tgt OpenImageIO::OpenImageIO OpenImageIO::OpenImageIO_Util)
  if(TARGET ${tgt})
    get_target_property(_dirs ${tgt} INTERFACE_INCLUDE_DIRECTORIES)
    if(_dirs)
      set(_kept "")
      foreach(d ${_dirs})
        if(EXISTS "${d}" OR d MATCHES "^\\$<")
          list(APPEND _kept "${d}")
        endif()
      endforeach()
      set_target_properties(${tgt} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endif()
endforeach()

# SuiteSparse 5 ships neither CMake config nor pkg-config files.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
find_library(SPQR_LIBRARY spqr REQUIRED)
find_library(SUITESPARSECONFIG_LIBRARY suitesparseconfig REQUIRED)
add_library(SuiteSparse::CHOLMOD INTERFACE IMPORTED)
set_target_properties(SuiteSparse::CHOLMOD PROPERTIES
  INTERFACE_INCLUDE_DIRECTORIES "${CHOLMOD_INCLUDE_DIR}"
  INTERFACE_LINK_LIBRARIES "${SPQR_LIBRARY};${CHOLMOD_LIBRARY};${SUITESPARSECONFIG_LIBRARY}")

if(CHAMBERCAL_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()

# chambercal_add_test(<name> SOURCES ... LIBS ...): one gtest binary, tests
# discovered into CTest. The environment variable CHAMBERCAL_SHARED points at
# ../shared (real datasets) when it exists; tests skip cleanly otherwise.
get_filename_component(CHAMBERCAL_SHARED_DIR "${PROJECT_SOURCE_DIR}/../shared" ABSOLUTE)
function(chambercal_add_test name)
  if(NOT CHAMBERCAL_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    CHAMBERCAL_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    CHAMBERCAL_SHARED_DIR="${CHAMBERCAL_SHARED_DIR}"
    CHAMBERCAL_BINARY="$<TARGET_FILE:chambercal>")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

add_subdirectory(core)
add_subdirectory(ingest)
add_subdirectory(fit)
add_subdirectory(thermal)
add_subdirectory(report)
add_subdirectory(datasets)
add_subdirectory(app)
add_subdirectory(examples)
if(CHAMBERCAL_BUILD_TESTS)
  add_subdirectory(tests)
endif()
