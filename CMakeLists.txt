cmake_minimum_required(VERSION 3.22)
project(chambercal VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

include(GNUInstallDirs)
# The installed headers' root: sources include "core/artifacts.h", so
# consumers get -I<prefix>/include/chambercal.
set(CHAMBERCAL_INSTALL_INCLUDEDIR "${CMAKE_INSTALL_INCLUDEDIR}/chambercal")

option(CHAMBERCAL_BUILD_TESTS "Build the test suite" ON)
option(CHAMBERCAL_BUILD_BENCHMARKS "Build the benchmarks" ON)
option(CHAMBERCAL_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(CHAMBERCAL_FUZZ "Build the libFuzzer targets of fuzz/ (clang; cmake --preset fuzz)" OFF)
option(CHAMBERCAL_PRECOMPILE_HEADERS
  "Share precompiled standard, Eigen, JSON and GoogleTest headers between targets (GCC; build time only)"
  ON)

add_compile_options(-Wall -Wextra)
# GCC 12 reports false -Wrestrict positives inside libstdc++ string concatenation
# (GCC PR 105329); they are not in project code.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  add_compile_options(-Wno-restrict)
  # libstdc++'s char_traits.h turns off -Wstringop-overflow, -Wstringop-overread
  # and -Warray-bounds for its own memcpy with #pragma GCC diagnostic, but
  # GCC 12 does not keep diagnostic pragmas in a precompiled header (GCC PR
  # 64117, fixed in GCC 13), so with precompiled headers the same std::string
  # concatenation false positives appear in a dozen project files. Those three
  # are turned off only in that configuration; a build with
  # -DCHAMBERCAL_PRECOMPILE_HEADERS=OFF keeps them.
  if(CHAMBERCAL_PRECOMPILE_HEADERS)
    add_compile_options(-Wno-stringop-overflow -Wno-stringop-overread -Wno-array-bounds)
  endif()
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
  set_property(GLOBAL APPEND PROPERTY CHAMBERCAL_TEST_TARGETS ${name})
endfunction()

add_subdirectory(core)
add_subdirectory(ingest)
add_subdirectory(fit)
add_subdirectory(thermal)
add_subdirectory(report)
add_subdirectory(db)
add_subdirectory(datasets)
add_subdirectory(app)
add_subdirectory(examples)
add_subdirectory(python)
if(CHAMBERCAL_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(CHAMBERCAL_FUZZ)
  add_subdirectory(fuzz)
endif()

# Install (cmake --install build --prefix P, or make install PREFIX=P):
#   P/bin/chambercal                        the binary (the project's libraries linked in)
#   P/lib/chambercal/libchambercal_png.so   the PNG module the report stage loads
#   P/share/chambercal/profiles/            the sensor profiles
#   P/include/chambercal/{core,thermal}/    headers of chambercal::compensation
#   P/<libdir>/libchambercal_{core,compensation}.a, P/<libdir>/cmake/chambercal/
#   (find_package(chambercal) -> chambercal::compensation) and
#   P/<libdir>/pkgconfig/chambercal.pc
# The binary finds the module and the profiles relative to its own folder
# (report/png_writer.cc, core/profile.cc DefaultProfilesDir), so those three
# places are fixed rather than GNUInstallDirs variables. The libraries are
# static and built without -fPIC: they link into executables, not into shared
# libraries.
install(TARGETS chambercal RUNTIME DESTINATION bin)
install(TARGETS chambercal_png LIBRARY DESTINATION lib/chambercal)
install(DIRECTORY datasets/profiles/ DESTINATION share/chambercal/profiles)
install(FILES core/artifacts.h core/error.h core/pose_plan.h core/profile.h core/sensor_model.h
        DESTINATION ${CHAMBERCAL_INSTALL_INCLUDEDIR}/core)
install(FILES thermal/compensator.h DESTINATION ${CHAMBERCAL_INSTALL_INCLUDEDIR}/thermal)
install(TARGETS chambercal_core chambercal_compensation EXPORT chambercalTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
set(_cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/chambercal)
install(EXPORT chambercalTargets NAMESPACE chambercal:: DESTINATION ${_cmake_dir})
include(CMakePackageConfigHelpers)
write_basic_package_version_file("${CMAKE_BINARY_DIR}/chambercalConfigVersion.cmake"
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES cmake/chambercalConfig.cmake "${CMAKE_BINARY_DIR}/chambercalConfigVersion.cmake"
        DESTINATION ${_cmake_dir})
# The .pc file names its prefix relative to its own folder, so that it stays
# right whatever --prefix the tree is installed with.
file(RELATIVE_PATH CHAMBERCAL_PC_PREFIX "/${CMAKE_INSTALL_LIBDIR}/pkgconfig" "/")
string(REGEX REPLACE "/$" "" CHAMBERCAL_PC_PREFIX "${CHAMBERCAL_PC_PREFIX}")
configure_file(cmake/chambercal.pc.in "${CMAKE_BINARY_DIR}/chambercal.pc" @ONLY)
install(FILES "${CMAKE_BINARY_DIR}/chambercal.pc" DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

# Build time: nearly every source includes Eigen and the same standard headers
# (the tests also GoogleTest), and parsing them is a large part of every
# file's compile time at any optimisation level. They are parsed once per
# build into two precompiled headers, one for the libraries and executables
# and one for the test binaries, which every such target reuses (REUSE_FROM).
# The compiled code is the same; only GCC is set up (a precompiled header GCC
# finds unusable is ignored with a warning and the headers are parsed as
# usual). Configure with -DCHAMBERCAL_PRECOMPILE_HEADERS=OFF to check that
# every source includes what it uses.
if(CHAMBERCAL_PRECOMPILE_HEADERS AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  set(_pch_headers
    <algorithm> <array> <chrono> <cmath> <cstdint> <cstdio> <cstdlib> <cstring> <filesystem>
    <fstream> <functional> <limits> <map> <memory> <optional> <random> <set> <sstream> <string>
    <string_view> <vector>
    <Eigen/Core> <Eigen/Cholesky> <Eigen/LU> <Eigen/QR> <Eigen/Geometry>
    <nlohmann/json.hpp>)
  file(CONFIGURE OUTPUT "${CMAKE_BINARY_DIR}/pch/chambercal_pch.cc"
       CONTENT "// Compiles the shared precompiled header (see the top-level CMakeLists.txt).\n")
  add_library(chambercal_pch OBJECT "${CMAKE_BINARY_DIR}/pch/chambercal_pch.cc")
  target_link_libraries(chambercal_pch PRIVATE Eigen3::Eigen nlohmann_json::nlohmann_json)
  target_precompile_headers(chambercal_pch PRIVATE ${_pch_headers})
  get_property(_test_targets GLOBAL PROPERTY CHAMBERCAL_TEST_TARGETS)
  if(_test_targets)
    add_library(chambercal_test_pch OBJECT "${CMAKE_BINARY_DIR}/pch/chambercal_pch.cc")
    target_link_libraries(chambercal_test_pch PRIVATE Eigen3::Eigen nlohmann_json::nlohmann_json
                                                      GTest::gtest)
    target_precompile_headers(chambercal_test_pch PRIVATE ${_pch_headers} <gtest/gtest.h>)
  endif()
  # Every static library and executable of the project (a shared library
  # would need position-independent code, a different compilation).
  set(_pch_dirs core ingest fit thermal report db datasets app examples)
  if(CHAMBERCAL_BUILD_TESTS)
    list(APPEND _pch_dirs tests)
  endif()
  foreach(_dir ${_pch_dirs})
    get_property(_targets DIRECTORY ${_dir} PROPERTY BUILDSYSTEM_TARGETS)
    foreach(_t ${_targets})
      get_target_property(_type ${_t} TYPE)
      if(_type STREQUAL "MODULE_LIBRARY" OR _type STREQUAL "SHARED_LIBRARY"
         OR _type STREQUAL "INTERFACE_LIBRARY" OR _type STREQUAL "UTILITY")
        continue()
      endif()
      if(_t IN_LIST _test_targets)
        target_precompile_headers(${_t} REUSE_FROM chambercal_test_pch)
      else()
        target_precompile_headers(${_t} REUSE_FROM chambercal_pch)
      endif()
    endforeach()
  endforeach()
endif()
