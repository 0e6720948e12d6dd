# The report stage: plots (cairo, written as PNG with OpenImageIO), the
# per-unit HTML report and PDF datasheet, and the fleet summary. cairo and
# OpenImageIO are private: the headers other folders include (report.h,
# fleet.h, limits.h, quantities.h) include neither.
#
# OpenImageIO lives in a module, libchambercal_png.so, that the library
# dlopen()s on the first PNG it writes (report/png_module.h): Debian's
# libOpenImageIO loads some 260 shared libraries, about a second of start-up
# that every chambercal subcommand would otherwise pay.
add_library(chambercal_png MODULE oiio_png_module.cc)
set_target_properties(chambercal_png PROPERTIES
  OUTPUT_NAME chambercal_png
  CXX_VISIBILITY_PRESET hidden
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/app)
target_link_libraries(chambercal_png PRIVATE OpenImageIO::OpenImageIO)

add_library(chambercal_report
  cairo_api.cc
  datasheet_pdf.cc
  figures.cc
  fleet.cc
  html_page.cc
  limits.cc
  plot.cc
  png_module.cc
  quantities.cc
  report.cc
  staging_dir.cc
  text.cc
)
target_include_directories(chambercal_report PUBLIC ${PROJECT_SOURCE_DIR})
# cairo is loaded at run time (report/cairo_api.h): its headers only, no link.
target_include_directories(chambercal_report PRIVATE
  $<TARGET_PROPERTY:PkgConfig::CAIRO,INTERFACE_INCLUDE_DIRECTORIES>)
target_link_libraries(chambercal_report
  PUBLIC chambercal_core
  PRIVATE nlohmann_json::nlohmann_json ${CMAKE_DL_LIBS})
# The library file the build found, beside the soname, for Cairo() to load.
find_library(CHAMBERCAL_CAIRO_LIBRARY NAMES cairo HINTS ${CAIRO_LIBRARY_DIRS} REQUIRED)
file(REAL_PATH "${CHAMBERCAL_CAIRO_LIBRARY}" CHAMBERCAL_CAIRO_REAL_PATH)
target_compile_definitions(chambercal_report PRIVATE
  CHAMBERCAL_PNG_MODULE_BUILD_PATH="$<TARGET_FILE:chambercal_png>"
  CHAMBERCAL_CAIRO_BUILD_PATH="${CHAMBERCAL_CAIRO_REAL_PATH}")
# Whatever links the report library needs the module built.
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
  LIBS chambercal_report chambercal_report_testing nlohmann_json::nlohmann_json)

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
