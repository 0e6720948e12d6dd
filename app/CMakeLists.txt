add_executable(chambercal
  main.cc
  simulate_command.cc
  ingest_command.cc
  fit_command.cc
  thermal_command.cc
  export_command.cc
  apply_command.cc
  report_command.cc
  fleet_command.cc
  db_command.cc
)
target_include_directories(chambercal PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(chambercal PRIVATE CHAMBERCAL_VERSION="${PROJECT_VERSION}")
target_link_libraries(chambercal PRIVATE
  chambercal_core chambercal_ingest chambercal_fit chambercal_thermal
  chambercal_report chambercal_datasets chambercal_db CLI11::CLI11)
# Build time: every command source includes CLI11 (app/commands.h), a
# header-only library whose objects each source would compile again. A unity
# build compiles the ten sources as two files (two, so that -j2 still has
# two to build).
set_target_properties(chambercal PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 5)
