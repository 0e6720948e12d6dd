add_library(chambercal_core
  artifacts.cc
  atomic_file.cc
  error.cc
  gravity.cc
  json_reader.cc
  json_writer.cc
  pose_plan.cc
  profile.cc
  sensor_model.cc
  sha256.cc
  statistics.cc
  text_util.cc
)
# Installed and exported as chambercal::core (the artifact readers and
# writers, under chambercal::compensation; see Install in the top-level
# CMakeLists.txt). nlohmann_json is header-only and used only inside the .cc
# files, so an installed static library needs nothing of it.
target_include_directories(chambercal_core PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}> $<INSTALL_INTERFACE:${CHAMBERCAL_INSTALL_INCLUDEDIR}>)
target_link_libraries(chambercal_core PUBLIC Eigen3::Eigen
  PRIVATE $<BUILD_INTERFACE:nlohmann_json::nlohmann_json>)
# The installed headers need C++17 (the project builds as C++20).
target_compile_features(chambercal_core PUBLIC cxx_std_17)
set_target_properties(chambercal_core PROPERTIES EXPORT_NAME core)

chambercal_add_test(core_test
  SOURCES sensor_model_test.cc artifacts_test.cc gravity_test.cc json_reader_test.cc
          json_writer_test.cc
          sha256_test.cc
  LIBS chambercal_core nlohmann_json::nlohmann_json)
