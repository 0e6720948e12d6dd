# The simulator: a virtual chamber, fixture and IMU writing chambercal logs
# with ground truth (see simulator.h and README.md).
add_library(chambercal_datasets
  chamber.cc
  dataflash_writer.cc
  fixture_motion.cc
  log_writer.cc
  random.cc
  ulog_writer.cc
  simulator.cc
  unit_model.cc
)
target_include_directories(chambercal_datasets PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(chambercal_datasets PUBLIC chambercal_core Eigen3::Eigen PRIVATE ZLIB::ZLIB)

chambercal_add_test(datasets_test
  SOURCES simulator_test.cc
  LIBS chambercal_datasets ZLIB::ZLIB)

if(CHAMBERCAL_BUILD_BENCHMARKS)
  add_executable(simulator_benchmark simulator_benchmark.cc)
  target_link_libraries(simulator_benchmark PRIVATE chambercal_datasets)
endif()
