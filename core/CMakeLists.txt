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
target_include_directories(chambercal_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(chambercal_core PUBLIC Eigen3::Eigen
  PRIVATE nlohmann_json::nlohmann_json)

chambercal_add_test(core_test
  SOURCES sensor_model_test.cc artifacts_test.cc gravity_test.cc json_reader_test.cc
          json_writer_test.cc
          sha256_test.cc
  LIBS chambercal_core nlohmann_json::nlohmann_json)
