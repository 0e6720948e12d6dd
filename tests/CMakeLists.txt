# End-to-end test simulate -> ingest -> fit -> thermal -> report against the
# simulator's truth.
chambercal_add_test(end_to_end_test
  SOURCES end_to_end_test.cc
  LIBS chambercal_fit chambercal_core)
target_include_directories(end_to_end_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(end_to_end_test chambercal)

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

# The consistency gate through the command line: rig effects and a
# mislabelled pose are flagged by fit, refused by thermal, failed by report.
chambercal_add_test(consistency_gate_test
  SOURCES consistency_gate_test.cc
  LIBS chambercal_core)
target_include_directories(consistency_gate_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(consistency_gate_test chambercal)
