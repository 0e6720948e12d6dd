# End-to-end test simulate -> ingest -> fit -> thermal against the simulator's
# truth. Off by default until it has been run green on a clean clone.
option(CHAMBERCAL_E2E_TESTS "Build the end-to-end tests (tests/end_to_end_test.cc)" OFF)
if(CHAMBERCAL_E2E_TESTS)
  chambercal_add_test(end_to_end_test
    SOURCES end_to_end_test.cc
    LIBS chambercal_fit chambercal_core)
  target_include_directories(end_to_end_test PRIVATE ${PROJECT_SOURCE_DIR})
  add_dependencies(end_to_end_test chambercal)
endif()

# Hardening: bad input through the command line, atomic outputs under SIGKILL,
# byte-identical artifacts across runs and thread counts.
chambercal_add_test(bad_input_test
  SOURCES bad_input_test.cc
  LIBS chambercal_core nlohmann_json::nlohmann_json ZLIB::ZLIB)
target_include_directories(bad_input_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(bad_input_test chambercal)
chambercal_add_test(atomic_kill_test
  SOURCES atomic_kill_test.cc
  LIBS chambercal_core)
target_include_directories(atomic_kill_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(atomic_kill_test chambercal)
chambercal_add_test(determinism_test
  SOURCES determinism_test.cc
  LIBS chambercal_core)
target_include_directories(determinism_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(determinism_test chambercal)
