// The calibration records of a fleet in one SQLite database: every
// calibration of every unit (who, when, how, the content hash of its
// model.json, PASS/FAIL and its key figures), the model itself, and the
// queries over time (the history of a unit's parameters across
// recalibrations, the calibration valid at a date).
//
// Schema (PRAGMA user_version = the schema version; Open() migrates an older
// database one version at a time, each step in its own transaction, and
// refuses a newer one):
//   v1  models(sha256 PRIMARY KEY, bytes)           the model.json bytes
//       calibrations(id, unit_id, accel_device_id, gyro_device_id, date,
//                    profile, method, model_sha256 -> models, verdict,
//                    t_ref_c, t_min_c, t_max_c, source, UNIQUE(unit_id, model_sha256))
//       figures(calibration_id -> calibrations, name, value, std_dev)
//   v2  index calibrations(unit_id, date)            history / latest
//
// Concurrency: the database is in WAL mode with a busy timeout, so parallel
// `make -j` jobs adding records wait for each other instead of failing; each
// Add() is one IMMEDIATE transaction, so a writer killed at any point leaves
// either its whole record or nothing. All failures throw chambercal::Error
// (kIo for the database file, kInput for bad records, kUsage for bad dates).
#pragma once

#include <optional>
#include <string>
#include <vector>

struct sqlite3;

namespace chambercal::db {

inline constexpr int kSchemaVersion = 2;

enum class Verdict { kPass, kFail };
const char* VerdictName(Verdict v);  // "PASS" / "FAIL"

// One number of a calibration: a parameter at t_ref ("accel.b_x") with its
// 1-sigma uncertainty (0 when unknown).
struct Figure {
  std::string name;
  double value = 0;
  double std_dev = 0;
};

struct CalibrationRecord {
  long long id = 0;  // assigned by Add()
  std::string unit_id;
  std::string accel_device_id, gyro_device_id;  // empty when not known
  // UTC, "YYYY-MM-DDTHH:MM:SSZ" (NormalizeDate).
  std::string date;
  std::string profile;  // sensor profile, empty when none
  std::string method;   // the model's method ("two_stage", "joint")
  std::string model_sha256;
  Verdict verdict = Verdict::kPass;
  double t_ref_c = 0, t_min_c = 0, t_max_c = 0;
  std::string source;  // where the model came from (its path as given)
  std::vector<Figure> figures;
};

// "YYYY-MM-DD" (start of the day, or its end with end_of_day) or
// "YYYY-MM-DDTHH:MM:SS[Z]" to "YYYY-MM-DDTHH:MM:SSZ". Throws kUsage otherwise.
std::string NormalizeDate(const std::string& date, bool end_of_day = false);

class CalibrationDb {
 public:
  // Opens (creating when missing) and migrates to `schema_version` (tests
  // open older versions). busy_timeout_ms: how long a writer waits for another.
  explicit CalibrationDb(const std::string& path, int schema_version = kSchemaVersion,
                         int busy_timeout_ms = 60000);
  ~CalibrationDb();
  CalibrationDb(const CalibrationDb&) = delete;
  CalibrationDb& operator=(const CalibrationDb&) = delete;

  int SchemaVersion();

  // Stores the record and the model bytes (whose SHA-256 replaces
  // record.model_sha256) in one transaction. A calibration of the same unit
  // with the same model bytes is recorded once: then nothing is written,
  // *added is false and the id is the existing one's.
  long long Add(CalibrationRecord record, const std::string& model_bytes, bool* added = nullptr);

  // Records ordered by unit, date, id; `unit_id` empty: all units. Without
  // their figures unless with_figures.
  std::vector<CalibrationRecord> List(const std::string& unit_id = {}, bool with_figures = false);
  // The calibration of the unit in force at `date` (normalized): the latest
  // with date <= it. None when the unit had none then.
  std::optional<CalibrationRecord> Latest(const std::string& unit_id, const std::string& date);
  // Latest() of every unit.
  std::vector<CalibrationRecord> LatestOfEachUnit(const std::string& date);
  // The model.json bytes of a hash.
  std::string ModelBytes(const std::string& sha256);
  // PRAGMA integrity_check and the foreign keys: empty when consistent.
  std::string CheckConsistency();

 private:
  void SetWalMode(int busy_timeout_ms);
  void Exec(const std::string& sql);
  void Migrate(int target);
  std::vector<Figure> Figures(long long id);
  std::vector<CalibrationRecord> Query(const std::string& where,
                                       const std::vector<std::string>& args, bool with_figures);

  sqlite3* db_ = nullptr;
  std::string path_;
};

// How one figure moved across a unit's calibrations (oldest first).
struct FigureHistory {
  std::string name;
  std::vector<double> values, std_devs;  // per calibration; NaN where missing
  // Last minus first, and that over its combined 1-sigma (0 when unknown).
  double change = 0, z = 0;
};
std::vector<FigureHistory> History(const std::vector<CalibrationRecord>& calibrations);

}  // namespace chambercal::db
