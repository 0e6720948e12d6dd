# Placeholder: the thermal library until its sources land.
add_library(chambercal_thermal INTERFACE)
target_link_libraries(chambercal_thermal INTERFACE chambercal_core)
