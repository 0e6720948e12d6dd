add_library(chambercal_ingest
  allan.cc
  assemble_plateaus.cc
  bad_rows.cc
  binary_log.cc
  dataflash_reader.cc
  large_buffer.cc
  ingest.cc
  ingest_inputs.cc
  log_reader.cc
  parse_block.cc
  pose_checks.cc
  segmentation.cc
  ulog_reader.cc
)
target_link_libraries(chambercal_ingest
  PUBLIC chambercal_core
  PRIVATE ZLIB::ZLIB Threads::Threads)
# gzip logs are decompressed with ISA-L's igzip when it is installed
# (libisal-dev; ingest of a gzip log 2.5 x as fast as with zlib), else with
# zlib.
option(CHAMBERCAL_ISAL "Decompress gzip logs with ISA-L when it is installed" ON)
if(CHAMBERCAL_ISAL)
  find_path(ISAL_INCLUDE_DIR isa-l/igzip_lib.h)
  find_library(ISAL_LIBRARY isal)
endif()
if(CHAMBERCAL_ISAL AND ISAL_INCLUDE_DIR AND ISAL_LIBRARY)
  message(STATUS "ingest: gzip logs decompress with ISA-L (${ISAL_LIBRARY})")
  target_include_directories(chambercal_ingest PRIVATE ${ISAL_INCLUDE_DIR})
  target_link_libraries(chambercal_ingest PRIVATE ${ISAL_LIBRARY})
  target_compile_definitions(chambercal_ingest PRIVATE CHAMBERCAL_HAVE_ISAL=1)
else()
  message(STATUS "ingest: gzip logs decompress with zlib (ISA-L: CHAMBERCAL_ISAL off, or libisal-dev not found)")
endif()

chambercal_add_test(ingest_test
  SOURCES log_reader_test.cc large_buffer_test.cc allan_test.cc segmentation_test.cc ingest_test.cc profile_test.cc
  LIBS chambercal_ingest ZLIB::ZLIB)

# ULog: the real log of ../shared/datasets/px4_ulog (skips without it) and
# files the tests write with datasets/ulog_writer.h.
chambercal_add_test(ulog_reader_test
  SOURCES ulog_reader_test.cc
  LIBS chambercal_ingest chambercal_datasets ZLIB::ZLIB)

# DataFlash: files the tests write with datasets/dataflash_writer.h.
chambercal_add_test(dataflash_reader_test
  SOURCES dataflash_reader_test.cc
  LIBS chambercal_ingest chambercal_datasets ZLIB::ZLIB)

if(CHAMBERCAL_BUILD_BENCHMARKS)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_executable(ingest_benchmark ingest_benchmark.cc)
    target_link_libraries(ingest_benchmark PRIVATE chambercal_ingest chambercal_datasets
                                                   ZLIB::ZLIB benchmark::benchmark)
  endif()
endif()
