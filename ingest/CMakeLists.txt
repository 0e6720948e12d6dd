add_library(chambercal_ingest
  allan.cc
  large_buffer.cc
  ingest.cc
  log_reader.cc
  segmentation.cc
)
target_link_libraries(chambercal_ingest
  PUBLIC chambercal_core
  PRIVATE ZLIB::ZLIB Threads::Threads)

chambercal_add_test(ingest_test
  SOURCES log_reader_test.cc large_buffer_test.cc allan_test.cc segmentation_test.cc ingest_test.cc profile_test.cc
  LIBS chambercal_ingest ZLIB::ZLIB)

if(CHAMBERCAL_BUILD_BENCHMARKS)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_executable(ingest_benchmark ingest_benchmark.cc)
    target_link_libraries(ingest_benchmark PRIVATE chambercal_ingest ZLIB::ZLIB
                                                   benchmark::benchmark)
  endif()
endif()
