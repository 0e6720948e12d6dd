add_library(chambercal_thermal
  compensator.cc
  thermal_fit.cc
)
target_include_directories(chambercal_thermal PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(chambercal_thermal PUBLIC chambercal_core chambercal_fit
  PRIVATE PkgConfig::IPOPT SuiteSparse::CHOLMOD)

chambercal_add_test(thermal_test
  SOURCES thermal_fit_test.cc
  LIBS chambercal_thermal)
