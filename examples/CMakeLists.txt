# Examples: the batch Makefile (examples/batch/Makefile) and its test, which
# runs it with GNU Make on three simulated units; the program of
# examples/consumer/, a project of its own built against an installed
# chambercal (tests/install_test.sh), built here as well against the
# libraries of this tree, whose output the test compares with it.
add_executable(chambercal_consumer_example consumer/main.cc)
target_link_libraries(chambercal_consumer_example PRIVATE chambercal_compensation)

if(CHAMBERCAL_BUILD_TESTS)
  find_program(CHAMBERCAL_GNU_MAKE NAMES gmake make DOC "GNU Make for the batch Makefile test")
  chambercal_add_test(batch_makefile_test
    SOURCES batch/batch_makefile_test.cc
    LIBS chambercal_core)
  target_include_directories(batch_makefile_test PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(batch_makefile_test PRIVATE
    CHAMBERCAL_GNU_MAKE="${CHAMBERCAL_GNU_MAKE}"
    CHAMBERCAL_BATCH_MAKEFILE="${CMAKE_CURRENT_SOURCE_DIR}/batch/Makefile")
  add_dependencies(batch_makefile_test chambercal)
endif()
