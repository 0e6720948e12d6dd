# Placeholder: the fit library until its sources land.
add_library(chambercal_fit INTERFACE)
target_link_libraries(chambercal_fit INTERFACE chambercal_core)
