add_library(chambercal_fit
  fit_stage.cc
  least_squares.cc
  static_fit.cc
)
target_include_directories(chambercal_fit PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(chambercal_fit PUBLIC chambercal_core PRIVATE PkgConfig::IPOPT)

chambercal_add_test(fit_test
  SOURCES least_squares_test.cc static_fit_test.cc
  LIBS chambercal_fit)
