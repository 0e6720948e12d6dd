add_library(chambercal_ingest
  allan.cc
  ingest.cc
  log_reader.cc
  segmentation.cc
)
target_link_libraries(chambercal_ingest
  PUBLIC chambercal_core
  PRIVATE ZLIB::ZLIB Threads::Threads)
