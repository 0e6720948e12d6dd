# The Python module `chambercal` (pybind11): the artifact readers and
# chambercal::Compensator over numpy arrays (python/module.cc). Built when
# pybind11 (Debian: pybind11-dev) and the Python headers are found; without
# them the module is skipped and its test reports "skipped".
#
# Python is Debian's /usr/bin/python3 when it exists (its numpy comes from
# python3-numpy); configure with -DPython_EXECUTABLE=... for another.
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python the module is built for")
endif()
find_package(Python 3.7 COMPONENTS Interpreter Development.Module)
if(Python_FOUND)
  set(PYBIND11_FINDPYTHON ON)
  find_package(pybind11 2.6 CONFIG QUIET)
  # Installed under the prefix as CPython lays out site-packages (a virtual
  # environment at the prefix imports it as it is; README: Python).
  set(CHAMBERCAL_INSTALL_PYTHONDIR
      "lib/python${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}/site-packages"
      CACHE STRING "Folder (relative to the prefix) the Python module is installed to")
endif()

# Without pybind11, and under the sanitizers (an instrumented module cannot
# be loaded into an uninstrumented Python: the sanitizer runtime must be the
# first library of the process), the module is skipped.
if(NOT pybind11_FOUND)
  set(_skipped "pybind11 or the Python headers not found")
  message(STATUS "${_skipped}: the Python module is not built "
                 "(Debian: apt-get install pybind11-dev python3-dev python3-numpy)")
elseif(CHAMBERCAL_SANITIZE OR CHAMBERCAL_FUZZ)
  set(_skipped "the Python module is not built with the sanitizers")
endif()
if(DEFINED _skipped)
  # The target the Makefile's install builds, doing nothing.
  add_custom_target(chambercal_python)
  if(CHAMBERCAL_BUILD_TESTS)
    add_test(NAME python_test COMMAND sh -c "echo '${_skipped}'; exit 77")
    set_tests_properties(python_test PROPERTIES SKIP_RETURN_CODE 77)
  endif()
  return()
endif()

# A Python module is a shared object, so its code must be position
# independent; the project's static libraries are not (top-level
# CMakeLists.txt, Install), so the module compiles the sources of
# chambercal::compensation (the core library and compensator.cc) again with
# -fPIC. NO_EXTRAS: no link-time optimisation, the compiler flags of the rest
# of the build, so Model.apply computes what `chambercal apply` does.
get_target_property(_core_sources chambercal_core SOURCES)
list(TRANSFORM _core_sources PREPEND "${PROJECT_SOURCE_DIR}/core/")
pybind11_add_module(chambercal_python MODULE NO_EXTRAS
  module.cc
  artifact_dicts.cc
  ${_core_sources}
  ${PROJECT_SOURCE_DIR}/thermal/compensator.cc)
set_target_properties(chambercal_python PROPERTIES OUTPUT_NAME chambercal)
target_include_directories(chambercal_python PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(chambercal_python PRIVATE Eigen3::Eigen nlohmann_json::nlohmann_json)
target_compile_definitions(chambercal_python PRIVATE CHAMBERCAL_VERSION="${PROJECT_VERSION}")
install(TARGETS chambercal_python LIBRARY DESTINATION ${CHAMBERCAL_INSTALL_PYTHONDIR})

# python_test.py against the module of this build tree and the binary.
if(CHAMBERCAL_BUILD_TESTS)
  add_test(NAME python_test
    COMMAND ${Python_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/python_test.py
            $<TARGET_FILE:chambercal>)
  set_tests_properties(python_test PROPERTIES
    ENVIRONMENT "PYTHONPATH=$<TARGET_FILE_DIR:chambercal_python>"
    TIMEOUT 300)
endif()
