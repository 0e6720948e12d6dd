# find_package(chambercal) for an installed chambercal: the target
# chambercal::compensation (thermal/compensator.h: per-sample compensation
# with a model.json) and chambercal::core under it (core/artifacts.h: the
# artifact readers and writers). Their headers use Eigen.
include(CMakeFindDependencyMacro)
find_dependency(Eigen3 3.4 NO_MODULE)
include("${CMAKE_CURRENT_LIST_DIR}/chambercalTargets.cmake")
