# The thermal stage: temperature models (two-stage regression, joint
# refinement with Ipopt + CHOLMOD), hysteresis, per-sample and whole-log
# compensation, firmware exports. Ipopt is reached through fit/'s
# SolveLeastSquares; CHOLMOD is private to cholmod_solve.cc.
#
# Per-sample compensation (compensator.h) is a library of its own, installed
# and exported as chambercal::compensation: it needs only the core library
# (the model reader), not Ipopt or CHOLMOD.
add_library(chambercal_compensation compensator.cc)
target_include_directories(chambercal_compensation PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}> $<INSTALL_INTERFACE:${CHAMBERCAL_INSTALL_INCLUDEDIR}>)
target_link_libraries(chambercal_compensation PUBLIC chambercal_core)
set_target_properties(chambercal_compensation PROPERTIES EXPORT_NAME compensation)

add_library(chambercal_thermal
  apply.cc
  cholmod_solve.cc
  evaluation.cc
  export.cc
  g_sensitivity_model.cc
  kalibr_export.cc
  joint_fit.cc
  joint_problem.cc
  offsets_model.cc
  order_selection.cc
  shrinkage.cc
  thermal_fit.cc
)
target_include_directories(chambercal_thermal PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(chambercal_thermal PUBLIC chambercal_core chambercal_compensation chambercal_fit
  PRIVATE SuiteSparse::CHOLMOD)

# Tests simulate sweeps with cubic truth (datasets/), fit them (fit/) and
# check the models against the truth; the CLI tests run the built binary.
chambercal_add_test(thermal_test
  SOURCES thermal_fit_test.cc joint_fit_test.cc export_test.cc apply_test.cc g_sensitivity_test.cc
  LIBS chambercal_thermal chambercal_datasets nlohmann_json::nlohmann_json)
chambercal_add_test(kalibr_export_test SOURCES kalibr_export_test.cc LIBS chambercal_thermal)
chambercal_add_test(offsets_model_test SOURCES offsets_model_test.cc LIBS chambercal_thermal)

if(CHAMBERCAL_BUILD_BENCHMARKS)
  # The Monte-Carlo accuracy study behind the stage's accuracy figures.
  add_executable(thermal_accuracy_study thermal_accuracy_study.cc)
  target_link_libraries(thermal_accuracy_study PRIVATE chambercal_thermal chambercal_datasets)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_executable(thermal_benchmark joint_fit_benchmark.cc)
    target_link_libraries(thermal_benchmark PRIVATE chambercal_thermal chambercal_datasets
                                                    benchmark::benchmark)
  endif()
endif()
