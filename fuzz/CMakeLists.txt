# libFuzzer targets of the parsers (configure with `cmake --preset fuzz`, run
# with fuzz/run.sh SECONDS). Included from the top level when CHAMBERCAL_FUZZ
# is ON. The libraries must be compiled with coverage instrumentation too
# (-fsanitize=fuzzer-no-link in CMAKE_CXX_FLAGS, as the preset does), or the
# fuzzer is blind inside them.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "CHAMBERCAL_FUZZ needs clang (libFuzzer): configure with --preset fuzz")
endif()
if(NOT CMAKE_CXX_FLAGS MATCHES "fuzzer-no-link")
  message(FATAL_ERROR "CHAMBERCAL_FUZZ needs -fsanitize=fuzzer-no-link,address,undefined in "
                      "CMAKE_CXX_FLAGS so that the libraries are instrumented: configure with "
                      "--preset fuzz")
endif()

add_custom_target(chambercal_fuzzers)

# chambercal_add_fuzzer(<name> SOURCES ... LIBS ... [DEFINITIONS ...]): sources
# relative to this folder; the executable goes to <build>/fuzz/<name>.
function(chambercal_add_fuzzer name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS;DEFINITIONS" ${ARGN})
  list(TRANSFORM ARG_SOURCES PREPEND "${CMAKE_CURRENT_LIST_DIR}/")
  add_executable(${name} ${ARG_SOURCES})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/fuzz")
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS})
  target_compile_definitions(${name} PRIVATE ${ARG_DEFINITIONS})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  add_dependencies(chambercal_fuzzers ${name})
endfunction()

chambercal_add_fuzzer(pose_plan_fuzzer SOURCES pose_plan_fuzzer.cc LIBS chambercal_core)
set(_kinds plateaus fit model truth)
set(_index 1)
foreach(kind ${_kinds})
  chambercal_add_fuzzer(${kind}_fuzzer SOURCES artifact_fuzzer.cc LIBS chambercal_core
                        DEFINITIONS CHAMBERCAL_FUZZ_ARTIFACT=${_index})
  math(EXPR _index "${_index} + 1")
endforeach()

# The log reader exists once ingest/ builds a real library.
get_target_property(_ingest_type chambercal_ingest TYPE)
if(_ingest_type STREQUAL "INTERFACE_LIBRARY")
  message(STATUS "fuzz: chambercal_ingest is a placeholder; no log reader fuzzer")
else()
  chambercal_add_fuzzer(log_reader_fuzzer SOURCES log_reader_fuzzer.cc LIBS chambercal_ingest)
  chambercal_add_fuzzer(ulog_reader_fuzzer SOURCES ulog_reader_fuzzer.cc LIBS chambercal_ingest)
  chambercal_add_fuzzer(dataflash_reader_fuzzer SOURCES dataflash_reader_fuzzer.cc
                        LIBS chambercal_ingest)
  chambercal_add_fuzzer(ingest_fuzzer SOURCES ingest_fuzzer.cc LIBS chambercal_ingest
                        DEFINITIONS CHAMBERCAL_PROFILES_DIR="${PROJECT_SOURCE_DIR}/datasets/profiles")
endif()
