#include "db/calibration_db.h"

#include <cstdio>
#include <gtest/gtest.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <thread>

#include "core/error.h"
#include "core/sha256.h"

namespace chambercal::db {
namespace {

namespace fs = std::filesystem;

fs::path TempDir() {
  return fs::temp_directory_path() / ("chambercal_db_test_" + std::to_string(::getpid()));
}

// Removes the test databases at the end of the run.
class TempDirCleanup : public ::testing::Environment {
 public:
  void TearDown() override { fs::remove_all(TempDir()); }
};
const auto* const kCleanup = ::testing::AddGlobalTestEnvironment(new TempDirCleanup);

std::string TempDb(const std::string& name) {
  const fs::path dir = TempDir();
  fs::create_directories(dir);
  const fs::path p = dir / name;
  for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(p.string() + suffix);
  return p.string();
}

constexpr int kFigures = 24;

CalibrationRecord Record(const std::string& unit, const std::string& date, double b_x) {
  CalibrationRecord r;
  r.unit_id = unit;
  r.date = date;
  r.method = "joint";
  r.profile = "mpu6050";
  r.verdict = b_x < 100 ? Verdict::kPass : Verdict::kFail;
  r.t_ref_c = 25;
  r.t_min_c = -10;
  r.t_max_c = 60;
  for (int i = 0; i < kFigures; ++i) {
    r.figures.push_back({"p" + std::to_string(i), i == 0 ? b_x : i, 0.5});
  }
  return r;
}

// Rows of a table, read with a plain sqlite3 connection.
long long Count(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  EXPECT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  sqlite3_stmt* s = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr), SQLITE_OK) << sql;
  const long long n = sqlite3_step(s) == SQLITE_ROW ? sqlite3_column_int64(s, 0) : -1;
  sqlite3_finalize(s);
  sqlite3_close(db);
  return n;
}

TEST(CalibrationDb, AddListLatestAndHistory) {
  const std::string path = TempDb("basic.db");
  CalibrationDb db(path);
  EXPECT_EQ(db.SchemaVersion(), kSchemaVersion);
  bool added = false;
  const long long first = db.Add(Record("IMU-1", "2026-01-10", 10), "model v1", &added);
  EXPECT_TRUE(added);
  db.Add(Record("IMU-1", "2026-06-10T08:30:00Z", 13), "model v2");
  db.Add(Record("IMU-1", "2026-12-01", 200), "model v3");
  db.Add(Record("IMU-2", "2026-03-01", 5), "model v1");  // same bytes, other unit
  // The same unit with the same model bytes is recorded once.
  EXPECT_EQ(db.Add(Record("IMU-1", "2027-01-01", 10), "model v1", &added), first);
  EXPECT_FALSE(added);

  const auto all = db.List();
  ASSERT_EQ(all.size(), 4u);
  EXPECT_EQ(all[0].model_sha256, Sha256Hex("model v1"));
  EXPECT_EQ(all[1].date, "2026-06-10T08:30:00Z");
  EXPECT_EQ(db.ModelBytes(all[2].model_sha256), "model v3");

  // In force at a date: the latest at or before it (a day means its end).
  EXPECT_FALSE(db.Latest("IMU-1", NormalizeDate("2026-01-09", true)));
  EXPECT_EQ(db.Latest("IMU-1", NormalizeDate("2026-06-10", true))->date, "2026-06-10T08:30:00Z");
  EXPECT_EQ(db.Latest("IMU-1", NormalizeDate("2026-06-10T08:29:59Z"))->date,
            "2026-01-10T00:00:00Z");
  const auto latest = db.Latest("IMU-1", NormalizeDate("2030-01-01", true));
  ASSERT_TRUE(latest);
  EXPECT_EQ(latest->verdict, Verdict::kFail);
  ASSERT_EQ(latest->figures.size(), static_cast<size_t>(kFigures));
  EXPECT_EQ(latest->figures[0].value, 200);
  EXPECT_EQ(db.LatestOfEachUnit(NormalizeDate("2026-12-31", true)).size(), 2u);

  const auto history = History(db.List("IMU-1", true));
  ASSERT_EQ(history.size(), static_cast<size_t>(kFigures));
  EXPECT_EQ(history[0].values, (std::vector<double>{10, 13, 200}));
  EXPECT_DOUBLE_EQ(history[0].change, 190);
  EXPECT_DOUBLE_EQ(history[0].z, 190 / std::hypot(0.5, 0.5));
  EXPECT_EQ(history[1].change, 0);
  EXPECT_EQ(db.CheckConsistency(), "");
}

TEST(CalibrationDb, RefusesBadDatesAndRecords) {
  EXPECT_THROW(NormalizeDate("2026-13-01"), Error);
  EXPECT_THROW(NormalizeDate("26-01-01"), Error);
  EXPECT_THROW(NormalizeDate("2026-01-01 10:00:00"), Error);
  EXPECT_EQ(NormalizeDate("2026-01-01T10:00:00"), "2026-01-01T10:00:00Z");
  CalibrationDb db(TempDb("bad.db"));
  EXPECT_THROW(db.Add(Record("", "2026-01-01", 1), "m"), Error);
  EXPECT_THROW(db.Add(Record("U", "yesterday", 1), "m"), Error);
  EXPECT_TRUE(db.List().empty());
}

TEST(CalibrationDb, MigratesAnOlderSchemaAndRefusesANewerOne) {
  const std::string path = TempDb("migrate.db");
  {
    CalibrationDb v1(path, 1);
    EXPECT_EQ(v1.SchemaVersion(), 1);
    v1.Add(Record("IMU-1", "2026-01-10", 10), "m1");
  }
  EXPECT_EQ(Count(path,
                  "SELECT count(*) FROM sqlite_master WHERE type = 'index' AND name = "
                  "'calibrations_by_unit_date'"),
            0);
  {
    CalibrationDb db(path);
    EXPECT_EQ(db.SchemaVersion(), kSchemaVersion);
    ASSERT_EQ(db.List().size(), 1u);
  }
  EXPECT_EQ(Count(path,
                  "SELECT count(*) FROM sqlite_master WHERE type = 'index' AND name = "
                  "'calibrations_by_unit_date'"),
            1);
  sqlite3* raw = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &raw), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(raw, "PRAGMA user_version = 99", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(raw);
  EXPECT_THROW(CalibrationDb{path}, Error);
}

// Processes adding at once (as `make -j` jobs do): every record lands, once.
TEST(CalibrationDb, ConcurrentWriters) {
  const std::string path = TempDb("concurrent.db");
  constexpr int kWriters = 6, kEach = 15;
  std::vector<pid_t> pids;
  for (int w = 0; w < kWriters; ++w) {
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      int rc = 0;
      try {
        CalibrationDb db(path);  // the first ones create the schema at the same time
        for (int i = 0; i < kEach; ++i) {
          const std::string unit = "IMU-" + std::to_string(w);
          db.Add(Record(unit, "2026-01-" + std::to_string(10 + i), i),
                 unit + "/" + std::to_string(i));
        }
      } catch (const std::exception& e) {
        std::fprintf(stderr, "writer %d: %s\n", w, e.what());
        rc = 1;
      }
      ::_exit(rc);
    }
    pids.push_back(pid);
  }
  for (pid_t pid : pids) {
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  }
  CalibrationDb db(path);
  EXPECT_EQ(db.List().size(), static_cast<size_t>(kWriters * kEach));
  EXPECT_EQ(Count(path, "SELECT count(*) FROM figures"), kWriters * kEach * kFigures);
  EXPECT_EQ(db.CheckConsistency(), "");
}

// A writer killed (SIGKILL) inside its transaction, after the calibration
// row and before its figures: nothing of it is visible afterwards.
TEST(CalibrationDb, WriterKilledMidTransactionLeavesNothing) {
  const std::string path = TempDb("killed.db");
  CalibrationDb(path).Add(Record("IMU-1", "2026-01-10", 10), "m1");
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    sqlite3* raw = nullptr;
    sqlite3_open(path.c_str(), &raw);
    sqlite3_exec(raw,
                 "BEGIN IMMEDIATE;"
                 "INSERT INTO models VALUES('x', 'half');"
                 "INSERT INTO calibrations(unit_id, accel_device_id, gyro_device_id, date, "
                 "profile, method, model_sha256, verdict, t_ref_c, t_min_c, t_max_c, source) "
                 "VALUES('IMU-9', '', '', '2026-02-01T00:00:00Z', '', 'joint', 'x', 'PASS', 25, "
                 "0, 50, '');",
                 nullptr, nullptr, nullptr);
    ::kill(::getpid(), SIGKILL);
    ::_exit(3);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
  CalibrationDb db(path);
  EXPECT_EQ(db.CheckConsistency(), "");
  ASSERT_EQ(db.List().size(), 1u);
  EXPECT_EQ(Count(path, "SELECT count(*) FROM models"), 1);
  db.Add(Record("IMU-9", "2026-02-01", 1), "m9");  // the lock went with the writer
  EXPECT_EQ(db.List().size(), 2u);
}

// A writer adding in a loop, killed at an arbitrary moment: every record in
// the database is whole (all its figures), and the database stays usable.
TEST(CalibrationDb, WriterKilledAtAnyPointLeavesWholeRecords) {
  const std::string path = TempDb("killed_loop.db");
  CalibrationDb(path).Add(Record("IMU-0", "2026-01-01", 1), "first");
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    try {
      CalibrationDb db(path);
      for (int i = 0;; ++i) db.Add(Record("IMU-1", "2026-01-01", i), "loop " + std::to_string(i));
    } catch (...) {
    }
    ::_exit(1);
  }
  // Kill it once it is writing (three records in), 0-9 ms into a record.
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (Count(path, "SELECT count(*) FROM calibrations") < 4 &&
         std::chrono::steady_clock::now() < give_up) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(::getpid() % 10));
  ::kill(pid, SIGKILL);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  EXPECT_TRUE(WIFSIGNALED(status)) << "the writer stopped by itself: " << status;
  CalibrationDb db(path);
  EXPECT_EQ(db.CheckConsistency(), "");
  const long long n = Count(path, "SELECT count(*) FROM calibrations");
  EXPECT_GE(n, 4);
  EXPECT_EQ(Count(path, "SELECT count(*) FROM figures"), n * kFigures);
  EXPECT_EQ(Count(path,
                  "SELECT count(*) FROM calibrations c WHERE NOT EXISTS "
                  "(SELECT 1 FROM models m WHERE m.sha256 = c.model_sha256)"),
            0);
  db.Add(Record("IMU-2", "2026-01-01", 1), "after");
}

}  // namespace
}  // namespace chambercal::db
