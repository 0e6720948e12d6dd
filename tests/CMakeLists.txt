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
# Ingest's checks (clipping, pose labels) on simulated sweeps.
chambercal_add_test(ingest_checks_test
  SOURCES ingest_checks_test.cc
  LIBS chambercal_core)
target_include_directories(ingest_checks_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(ingest_checks_test chambercal)

# The nonlinearity check through the command line: a quadratic unit is
# significant in fit.json and on the datasheet, a linear one is not.
chambercal_add_test(nonlinearity_test
  SOURCES nonlinearity_test.cc
  LIBS chambercal_core)
target_include_directories(nonlinearity_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(nonlinearity_test chambercal)

# The datasheet's aging figure from the calibration database (db add, report --db).
chambercal_add_test(aging_report_test
  SOURCES aging_report_test.cc
  LIBS chambercal_core)
target_include_directories(aging_report_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(aging_report_test chambercal)

# PX4 ULog and DataFlash sweeps through ingest, fit, thermal and the PX4 /
# ArduPilot exports (device ids, instances).
chambercal_add_test(ulog_pipeline_test
  SOURCES ulog_pipeline_test.cc
  LIBS chambercal_core)
target_include_directories(ulog_pipeline_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(ulog_pipeline_test chambercal)
chambercal_add_test(offsets_ramp_test
  SOURCES offsets_ramp_test.cc
  LIBS chambercal_core)
target_include_directories(offsets_ramp_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(offsets_ramp_test chambercal)

# The installed tree on its own (tests/install_test.sh): the binary finds its
# profiles and PNG module without environment variables, and examples/consumer
# builds against it (CMake package and pkg-config) and computes what the
# in-tree library does. Not under the sanitizers: the consumer is built
# without them, and the installed libraries would need their runtime.
if(NOT CHAMBERCAL_SANITIZE)
  add_test(NAME install_test
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/install_test.sh ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}
            ${CMAKE_INSTALL_LIBDIR} $<TARGET_FILE:chambercal_consumer_example>)
  set_tests_properties(install_test PROPERTIES TIMEOUT 300)
endif()

# One sensor not determined by the sweep (static faces only: no gyroscope):
# fit and thermal model the other, apply passes it through, export and report
# refuse the model.
chambercal_add_test(sensor_not_determined_test
  SOURCES sensor_not_determined_test.cc
  LIBS chambercal_core)
target_include_directories(sensor_not_determined_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(sensor_not_determined_test chambercal)

# A turntable-free (Ferraris) session: plan rotation rows, ingest keeps the
# turns, fit takes the gyroscope's scale and misalignment from them.
chambercal_add_test(ferraris_test
  SOURCES ferraris_test.cc
  LIBS chambercal_core)
target_include_directories(ferraris_test PRIVATE ${PROJECT_SOURCE_DIR})
add_dependencies(ferraris_test chambercal)
