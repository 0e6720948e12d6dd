# Placeholder: the report library until its sources land.
add_library(chambercal_report INTERFACE)
target_link_libraries(chambercal_report INTERFACE chambercal_core)
