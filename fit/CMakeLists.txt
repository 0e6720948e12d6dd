add_library(chambercal_fit
  consistency.cc
  fit_stage.cc
  fit_util.cc
  g_sensitivity.cc
  ipopt_solver.cc
  known_rotation.cc
  least_squares.cc
  lever_arm.cc
  nonlinearity.cc
  offsets_fit.cc
  reference_free.cc
  reference_free_accel.cc
  reference_free_bound.cc
  reference_free_gyro.cc
  reference_free_joint.cc
  robust_loss.cc
  rotation.cc
  static_fit.cc
)
target_include_directories(chambercal_fit PUBLIC ${PROJECT_SOURCE_DIR})
# Ipopt (with MUMPS and BLAS/LAPACK) is private: only ipopt_solver.cc
# includes its headers, behind the types of least_squares.h.
target_link_libraries(chambercal_fit PUBLIC chambercal_core PRIVATE PkgConfig::IPOPT)

# Synthetic reference-free plateaus (static poses and the motions between
# them) for the tests, the Monte-Carlo study and the benchmarks.
add_library(chambercal_fit_testing STATIC testing/synthetic.cc)
target_include_directories(chambercal_fit_testing PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(chambercal_fit_testing PUBLIC chambercal_fit chambercal_core)

chambercal_add_test(fit_test
  SOURCES consistency_test.cc least_squares_test.cc ipopt_options_file_test.cc static_fit_test.cc
          rotation_test.cc reference_free_test.cc fit_stage_test.cc
          nonlinearity_test.cc g_sensitivity_test.cc
  LIBS chambercal_fit chambercal_fit_testing)

if(CHAMBERCAL_BUILD_BENCHMARKS)
  # Monte-Carlo study against the Cramer-Rao bound (a command, not a test):
  #   fit_montecarlo --trials 1000 --check
  add_executable(fit_montecarlo fit_montecarlo.cc)
  target_link_libraries(fit_montecarlo PRIVATE chambercal_fit chambercal_fit_testing
                                               chambercal_datasets)
  # Reported sigma against the errors on whole simulated sweeps (a command):
  #   sweep_study --mode reference-free --trials 50 --check
  add_executable(sweep_study sweep_study.cc)
  target_link_libraries(sweep_study PRIVATE chambercal_fit chambercal_ingest chambercal_datasets)
  # Fit time per plateau (Google Benchmark).
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_executable(fit_benchmark fit_benchmark.cc)
    target_link_libraries(fit_benchmark PRIVATE chambercal_fit chambercal_fit_testing
                                                chambercal_datasets benchmark::benchmark)
  endif()
endif()

# Real-data validation (skips without ../shared/datasets/imu_tk_xsens).
chambercal_add_test(fit_xsens_test
  SOURCES xsens_test.cc
  LIBS chambercal_fit chambercal_ingest)
