#include "db/calibration_db.h"

#include <sqlite3.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <map>

#include "core/error.h"
#include "core/sha256.h"

namespace chambercal::db {
namespace {

// Migration i creates schema version i + 1 from version i.
const char* const kMigrations[kSchemaVersion] = {
    R"(CREATE TABLE models(sha256 TEXT PRIMARY KEY, bytes BLOB NOT NULL);
       CREATE TABLE calibrations(
         id INTEGER PRIMARY KEY,
         unit_id TEXT NOT NULL,
         accel_device_id TEXT NOT NULL, gyro_device_id TEXT NOT NULL,
         date TEXT NOT NULL,
         profile TEXT NOT NULL, method TEXT NOT NULL,
         model_sha256 TEXT NOT NULL REFERENCES models(sha256),
         verdict TEXT NOT NULL CHECK(verdict IN ('PASS', 'FAIL')),
         t_ref_c REAL NOT NULL, t_min_c REAL NOT NULL, t_max_c REAL NOT NULL,
         source TEXT NOT NULL,
         UNIQUE(unit_id, model_sha256));
       CREATE TABLE figures(
         calibration_id INTEGER NOT NULL REFERENCES calibrations(id),
         name TEXT NOT NULL, value REAL NOT NULL, std_dev REAL NOT NULL,
         PRIMARY KEY(calibration_id, name));)",
    R"(CREATE INDEX calibrations_by_unit_date ON calibrations(unit_id, date);)",
};

// A prepared statement, finalized on scope exit.
class Statement {
 public:
  Statement(sqlite3* db, const std::string& sql, const std::string& path) : db_(db), path_(path) {
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt_, nullptr) != SQLITE_OK) Fail();
  }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  Statement& Bind(int i, const std::string& v) {
    if (sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT) !=
        SQLITE_OK) {
      Fail();
    }
    return *this;
  }
  Statement& BindBlob(int i, const std::string& v) {
    if (sqlite3_bind_blob(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT) !=
        SQLITE_OK) {
      Fail();
    }
    return *this;
  }
  Statement& Bind(int i, double v) {
    if (sqlite3_bind_double(stmt_, i, v) != SQLITE_OK) Fail();
    return *this;
  }
  Statement& Bind(int i, long long v) {
    if (sqlite3_bind_int64(stmt_, i, v) != SQLITE_OK) Fail();
    return *this;
  }
  // True while there is a row.
  bool Step() {
    const int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) return true;
    if (rc != SQLITE_DONE) Fail();
    return false;
  }
  std::string Text(int col) {
    const auto* p = reinterpret_cast<const char*>(sqlite3_column_blob(stmt_, col));
    return p ? std::string(p, static_cast<size_t>(sqlite3_column_bytes(stmt_, col))) : "";
  }
  double Double(int col) { return sqlite3_column_double(stmt_, col); }
  long long Int(int col) { return sqlite3_column_int64(stmt_, col); }

 private:
  [[noreturn]] void Fail() {
    throw Error(ErrorKind::kIo, path_ + ": " + sqlite3_errmsg(db_),
                "check that the file is a chambercal calibration database and is writable");
  }
  sqlite3* db_;
  sqlite3_stmt* stmt_ = nullptr;
  std::string path_;
};

bool Digits(const std::string& s, size_t from, size_t n) {
  for (size_t i = from; i < from + n; ++i) {
    if (i >= s.size() || s[i] < '0' || s[i] > '9') return false;
  }
  return true;
}

const char* const kColumns =
    "id, unit_id, accel_device_id, gyro_device_id, date, profile, method, model_sha256, "
    "verdict, t_ref_c, t_min_c, t_max_c, source";

CalibrationRecord RecordFromRow(Statement& s) {
  CalibrationRecord r;
  r.id = s.Int(0);
  r.unit_id = s.Text(1);
  r.accel_device_id = s.Text(2);
  r.gyro_device_id = s.Text(3);
  r.date = s.Text(4);
  r.profile = s.Text(5);
  r.method = s.Text(6);
  r.model_sha256 = s.Text(7);
  r.verdict = s.Text(8) == "PASS" ? Verdict::kPass : Verdict::kFail;
  r.t_ref_c = s.Double(9);
  r.t_min_c = s.Double(10);
  r.t_max_c = s.Double(11);
  r.source = s.Text(12);
  return r;
}

}  // namespace

const char* VerdictName(Verdict v) { return v == Verdict::kPass ? "PASS" : "FAIL"; }

std::string NormalizeDate(const std::string& date, bool end_of_day) {
  const bool day = date.size() == 10;
  const bool full = date.size() == 19 || (date.size() == 20 && date[19] == 'Z');
  const bool ok = (day || full) && Digits(date, 0, 4) && date[4] == '-' && Digits(date, 5, 2) &&
                  date[7] == '-' && Digits(date, 8, 2) &&
                  (day || (date[10] == 'T' && Digits(date, 11, 2) && date[13] == ':' &&
                           Digits(date, 14, 2) && date[16] == ':' && Digits(date, 17, 2)));
  const int month = ok ? std::stoi(date.substr(5, 2)) : 0;
  const int mday = ok ? std::stoi(date.substr(8, 2)) : 0;
  if (!ok || month < 1 || month > 12 || mday < 1 || mday > 31) {
    throw Error(ErrorKind::kUsage, "bad date '" + date + "'",
                "write it as YYYY-MM-DD or YYYY-MM-DDTHH:MM:SSZ (UTC)");
  }
  if (day) return date + (end_of_day ? "T23:59:59Z" : "T00:00:00Z");
  return date.substr(0, 19) + "Z";
}

CalibrationDb::CalibrationDb(const std::string& path, int schema_version, int busy_timeout_ms)
    : path_(path) {
  const int flags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX;
  if (sqlite3_open_v2(path.c_str(), &db_, flags, nullptr) != SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    throw Error(ErrorKind::kIo, path + ": cannot open the database: " + msg);
  }
  sqlite3_busy_timeout(db_, busy_timeout_ms);
  try {
    // WAL: readers do not block the writer, and a killed writer's
    // uncommitted transaction is never seen (its frames lack a commit
    // record). FULL sync: a committed record also survives a power loss.
    SetWalMode(busy_timeout_ms);
    Exec("PRAGMA synchronous = FULL; PRAGMA foreign_keys = ON;");
    Migrate(schema_version);
  } catch (...) {
    sqlite3_close(db_);
    throw;
  }
}

CalibrationDb::~CalibrationDb() { sqlite3_close(db_); }

// Switching a new database to WAL needs the file to itself, and SQLite answers
// SQLITE_BUSY there without calling the busy handler while another process
// opens it too (as parallel make jobs do): retry until the busy timeout.
void CalibrationDb::SetWalMode(int busy_timeout_ms) {
  for (int waited_ms = 0;; waited_ms += 10) {
    const int rc = sqlite3_exec(db_, "PRAGMA journal_mode = WAL", nullptr, nullptr, nullptr);
    if (rc == SQLITE_OK) return;
    if ((rc & 0xff) != SQLITE_BUSY || waited_ms >= busy_timeout_ms) {
      Exec("PRAGMA journal_mode = WAL");  // throws with SQLite's message
      return;
    }
    sqlite3_sleep(10);
  }
}

void CalibrationDb::Exec(const std::string& sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string msg = err ? err : sqlite3_errmsg(db_);
    sqlite3_free(err);
    throw Error(ErrorKind::kIo, path_ + ": " + msg,
                "check that the file is a chambercal calibration database and is writable");
  }
}

int CalibrationDb::SchemaVersion() {
  Statement s(db_, "PRAGMA user_version", path_);
  return s.Step() ? static_cast<int>(s.Int(0)) : 0;
}

void CalibrationDb::Migrate(int target) {
  // IMMEDIATE takes the write lock first, so two processes opening a new
  // database at once run each migration once: the second sees the version
  // the first committed.
  for (;;) {
    Exec("BEGIN IMMEDIATE");
    try {
      const int v = SchemaVersion();
      if (v > kSchemaVersion) {
        throw Error(ErrorKind::kInput,
                    path_ + ": schema version " + std::to_string(v) + " is newer than this " +
                        "chambercal's (" + std::to_string(kSchemaVersion) + ")",
                    "use a newer chambercal");
      }
      if (v >= target) {
        Exec("COMMIT");
        return;
      }
      Exec(kMigrations[v]);
      Exec("PRAGMA user_version = " + std::to_string(v + 1));
      Exec("COMMIT");
    } catch (...) {
      sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
      throw;
    }
  }
}

long long CalibrationDb::Add(CalibrationRecord r, const std::string& model_bytes, bool* added) {
  if (r.unit_id.empty()) throw Error(ErrorKind::kInput, "a calibration record without a unit id");
  r.date = NormalizeDate(r.date);
  r.model_sha256 = Sha256Hex(model_bytes);
  Exec("BEGIN IMMEDIATE");
  try {
    Statement find(db_, "SELECT id FROM calibrations WHERE unit_id = ?1 AND model_sha256 = ?2",
                   path_);
    find.Bind(1, r.unit_id).Bind(2, r.model_sha256);
    if (find.Step()) {
      const long long id = find.Int(0);
      Exec("COMMIT");
      if (added) *added = false;
      return id;
    }
    Statement model(db_, "INSERT OR IGNORE INTO models(sha256, bytes) VALUES(?1, ?2)", path_);
    model.Bind(1, r.model_sha256).BindBlob(2, model_bytes).Step();
    Statement cal(db_,
                  "INSERT INTO calibrations(unit_id, accel_device_id, gyro_device_id, date, "
                  "profile, method, model_sha256, verdict, t_ref_c, t_min_c, t_max_c, source) "
                  "VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)",
                  path_);
    cal.Bind(1, r.unit_id).Bind(2, r.accel_device_id).Bind(3, r.gyro_device_id).Bind(4, r.date);
    cal.Bind(5, r.profile).Bind(6, r.method).Bind(7, r.model_sha256);
    cal.Bind(8, std::string(VerdictName(r.verdict))).Bind(9, r.t_ref_c).Bind(10, r.t_min_c);
    cal.Bind(11, r.t_max_c).Bind(12, r.source).Step();
    const long long id = sqlite3_last_insert_rowid(db_);
    for (const Figure& f : r.figures) {
      Statement fig(db_,
                    "INSERT INTO figures(calibration_id, name, value, std_dev) "
                    "VALUES(?1, ?2, ?3, ?4)",
                    path_);
      fig.Bind(1, id).Bind(2, f.name).Bind(3, f.value).Bind(4, f.std_dev).Step();
    }
    Exec("COMMIT");
    if (added) *added = true;
    return id;
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

std::vector<Figure> CalibrationDb::Figures(long long id) {
  Statement s(db_,
              "SELECT name, value, std_dev FROM figures WHERE calibration_id = ?1 ORDER BY rowid",
              path_);
  s.Bind(1, id);
  std::vector<Figure> out;
  while (s.Step()) out.push_back({s.Text(0), s.Double(1), s.Double(2)});
  return out;
}

std::vector<CalibrationRecord> CalibrationDb::Query(const std::string& where,
                                                    const std::vector<std::string>& args,
                                                    bool with_figures) {
  Statement s(db_,
              std::string("SELECT ") + kColumns + " FROM calibrations " + where +
                  " ORDER BY unit_id, date, id",
              path_);
  for (size_t i = 0; i < args.size(); ++i) s.Bind(static_cast<int>(i + 1), args[i]);
  std::vector<CalibrationRecord> out;
  while (s.Step()) out.push_back(RecordFromRow(s));
  if (with_figures) {
    for (CalibrationRecord& r : out) r.figures = Figures(r.id);
  }
  return out;
}

std::vector<CalibrationRecord> CalibrationDb::List(const std::string& unit_id, bool with_figures) {
  if (unit_id.empty()) return Query("", {}, with_figures);
  return Query("WHERE unit_id = ?1", {unit_id}, with_figures);
}

std::optional<CalibrationRecord> CalibrationDb::Latest(const std::string& unit_id,
                                                       const std::string& date) {
  std::vector<CalibrationRecord> r =
      Query("WHERE unit_id = ?1 AND date <= ?2", {unit_id, date}, false);
  if (r.empty()) return std::nullopt;
  r.back().figures = Figures(r.back().id);
  return r.back();
}

std::vector<CalibrationRecord> CalibrationDb::LatestOfEachUnit(const std::string& date) {
  std::vector<CalibrationRecord> all = Query("WHERE date <= ?1", {date}, false);
  std::vector<CalibrationRecord> out;
  for (size_t i = 0; i < all.size(); ++i) {
    if (i + 1 == all.size() || all[i + 1].unit_id != all[i].unit_id) out.push_back(all[i]);
  }
  for (CalibrationRecord& r : out) r.figures = Figures(r.id);
  return out;
}

std::string CalibrationDb::ModelBytes(const std::string& sha256) {
  Statement s(db_, "SELECT bytes FROM models WHERE sha256 = ?1", path_);
  s.Bind(1, sha256);
  if (!s.Step()) throw Error(ErrorKind::kInput, path_ + ": no model with hash " + sha256);
  return s.Text(0);
}

std::string CalibrationDb::CheckConsistency() {
  std::string problems;
  Statement integrity(db_, "PRAGMA integrity_check", path_);
  while (integrity.Step()) {
    if (integrity.Text(0) != "ok") problems += integrity.Text(0) + "\n";
  }
  Statement fk(db_, "PRAGMA foreign_key_check", path_);
  while (fk.Step()) problems += "foreign key violation in " + fk.Text(0) + "\n";
  return problems;
}

std::vector<FigureHistory> History(const std::vector<CalibrationRecord>& calibrations) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<FigureHistory> out;
  std::map<std::string, size_t> index;
  const size_t n = calibrations.size();
  for (size_t c = 0; c < n; ++c) {
    for (const Figure& f : calibrations[c].figures) {
      auto [it, fresh] = index.emplace(f.name, out.size());
      if (fresh) out.push_back({f.name, std::vector<double>(n, nan), std::vector<double>(n, nan)});
      out[it->second].values[c] = f.value;
      out[it->second].std_devs[c] = f.std_dev;
    }
  }
  for (FigureHistory& h : out) {
    if (n == 0 || std::isnan(h.values.front()) || std::isnan(h.values.back())) continue;
    h.change = h.values.back() - h.values.front();
    const double s = std::hypot(h.std_devs.front(), h.std_devs.back());
    h.z = s > 0 ? h.change / s : 0;
  }
  return out;
}

}  // namespace chambercal::db
