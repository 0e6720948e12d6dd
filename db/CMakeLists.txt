# Calibration records in SQLite (db/calibration_db.h), keyed by the SHA-256
# content hash (core/sha256.h) of the models they name.
pkg_check_modules(SQLITE3 REQUIRED IMPORTED_TARGET sqlite3)
add_library(chambercal_db calibration_db.cc)
target_include_directories(chambercal_db PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(chambercal_db PUBLIC chambercal_core PRIVATE PkgConfig::SQLITE3)

chambercal_add_test(db_test
  SOURCES calibration_db_test.cc
  LIBS chambercal_db PkgConfig::SQLITE3)
