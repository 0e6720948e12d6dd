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
