# The report stage: plots (cairo, written as PNG with OpenImageIO), the
# per-unit HTML report and PDF datasheet, and the fleet summary. cairo and
# OpenImageIO are private: the headers other folders include (report.h,
# fleet.h, limits.h, quantities.h) include neither.
#
# The project's one plugin: OpenImageIO is linked only into the module
# libchambercal_png.so, which png_writer.cc dlopen()s on the first PNG,
# because Debian's OpenImageIO brings some 260 shared libraries that every
# chambercal process (ingest, fit, ... of a batch over hundreds of units)
# would otherwise load at start-up. The module is built beside the binary.
add_library(chambercal_png MODULE png_plugin_oiio.cc)
set_target_properties(chambercal_png PROPERTIES
  CXX_VISIBILITY_PRESET hidden
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/app)
target_link_libraries(chambercal_png PRIVATE OpenImageIO::OpenImageIO)

add_library(chambercal_report
  datasheet_pdf.cc
  figures.cc
  fleet.cc
  html_page.cc
  limits.cc
  model_scope.cc
  outlier_threshold.cc
  plot.cc
  png_writer.cc
  quantities.cc
  report.cc
  staging_dir.cc
  text.cc
)
target_include_directories(chambercal_report PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(chambercal_report
  PUBLIC chambercal_core
  PRIVATE chambercal_datasets nlohmann_json::nlohmann_json PkgConfig::CAIRO ${CMAKE_DL_LIBS})
# The module's place in the build tree, the last place png_writer.cc looks.
target_compile_definitions(chambercal_report PRIVATE
  CHAMBERCAL_PNG_PLUGIN_BUILD_PATH="$<TARGET_FILE:chambercal_png>")
# Whatever links the report library gets the module built.
add_dependencies(chambercal_report chambercal_png)

# Synthetic artifacts for the tests and the benchmark.
add_library(chambercal_report_testing STATIC testing/synthetic.cc)
target_link_libraries(chambercal_report_testing PUBLIC chambercal_core)

chambercal_add_test(report_test
  SOURCES
    text_test.cc
    limits_test.cc
    report_test.cc
    fleet_test.cc
    outlier_threshold_test.cc
  LIBS chambercal_report chambercal_report_testing chambercal_datasets nlohmann_json::nlohmann_json)

# Tests that read images with OpenImageIO: golden images (report/testdata/;
# regenerate after an intended change of the plots with
#   CHAMBERCAL_UPDATE_GOLDENS=1 ./report/report_image_test --gtest_filter='Golden*'
# then look at them and commit) and the headless Chromium screenshot.
chambercal_add_test(report_image_test
  SOURCES plot_test.cc chromium_test.cc
  LIBS chambercal_report chambercal_report_testing OpenImageIO::OpenImageIO)
if(CHAMBERCAL_BUILD_TESTS)
  foreach(t report_test report_image_test)
    target_compile_definitions(${t} PRIVATE
      CHAMBERCAL_REPORT_TEST_OUT="${CMAKE_CURRENT_BINARY_DIR}/test_out")
  endforeach()
endif()

if(CHAMBERCAL_BUILD_BENCHMARKS)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_executable(report_benchmark report_benchmark.cc)
    target_link_libraries(report_benchmark PRIVATE
      chambercal_report chambercal_report_testing benchmark::benchmark)
  endif()
endif()
