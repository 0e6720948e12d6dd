# The report stage: plots (cairo, written as PNG with OpenImageIO), the
# per-unit HTML report and PDF datasheet, and the fleet summary. cairo and
# OpenImageIO are private: the headers other folders include (report.h,
# fleet.h, limits.h, quantities.h) include neither.
add_library(chambercal_report
  datasheet_pdf.cc
  figures.cc
  fleet.cc
  html_page.cc
  limits.cc
  plot.cc
  quantities.cc
  report.cc
  staging_dir.cc
  text.cc
)
target_include_directories(chambercal_report PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(chambercal_report
  PUBLIC chambercal_core
  PRIVATE PkgConfig::CAIRO OpenImageIO::OpenImageIO nlohmann_json::nlohmann_json)

# Synthetic artifacts for the tests and the benchmark.
add_library(chambercal_report_testing STATIC testing/synthetic.cc)
target_link_libraries(chambercal_report_testing PUBLIC chambercal_core)

# Golden images: report/testdata/*.png. Regenerate them after an intended
# change of the plots with
#   CHAMBERCAL_UPDATE_GOLDENS=1 ctest -R report_test   (then review and commit)
chambercal_add_test(report_test
  SOURCES
    text_test.cc
    plot_test.cc
    limits_test.cc
    report_test.cc
    fleet_test.cc
    chromium_test.cc
  LIBS chambercal_report chambercal_report_testing OpenImageIO::OpenImageIO
       nlohmann_json::nlohmann_json)
if(CHAMBERCAL_BUILD_TESTS)
  target_compile_definitions(report_test PRIVATE
    CHAMBERCAL_REPORT_TEST_OUT="${CMAKE_CURRENT_BINARY_DIR}/test_out")
endif()

if(CHAMBERCAL_BUILD_BENCHMARKS)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_executable(report_benchmark report_benchmark.cc)
    target_link_libraries(report_benchmark PRIVATE
      chambercal_report chambercal_report_testing benchmark::benchmark)
  endif()
endif()
