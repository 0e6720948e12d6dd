# Placeholder: the ingest library until its sources land.
add_library(chambercal_ingest INTERFACE)
target_link_libraries(chambercal_ingest INTERFACE chambercal_core)
