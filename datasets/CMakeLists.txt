# Placeholder: the datasets library until its sources land.
add_library(chambercal_datasets INTERFACE)
target_link_libraries(chambercal_datasets INTERFACE chambercal_core)
