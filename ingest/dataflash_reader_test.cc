// DataFlash reader: files written here (several instances, an older IMU
// format, another field order, FMTU units and multipliers, cut and damaged
// files) and a simulated sweep through ingest, against the same sweep as
// CSV and as ULog.
#include "ingest/dataflash_reader.h"

#include <gtest/gtest.h>

#include <string>
#include <utility>
#include <vector>

#include "core/atomic_file.h"
#include "datasets/dataflash_writer.h"
#include "datasets/put_le.h"
#include "datasets/simulator.h"
#include "ingest/binary_log_test_util.h"
#include "ingest/ingest.h"
#include "ingest/test_util.h"

namespace chambercal::ingest {
namespace {

using testing::ExpectError;
using testing::TempDir;

constexpr uint8_t kGpsId = 10, kOldImuId = 30, kFmtuId = 20, kUnitId = 21, kMultId = 22;

DataflashImuSample Sample(int instance, int k) {
  DataflashImuSample s;
  s.time_us = 1000000 + 2500 * static_cast<uint64_t>(k) + 3 * static_cast<uint64_t>(instance);
  s.instance = static_cast<uint8_t>(instance);
  s.gyro = {0.01f * static_cast<float>(k), -0.5f, 0.125f + static_cast<float>(instance)};
  s.accel = {static_cast<float>(k) + 0.25f * static_cast<float>(instance), 0.5f, -9.75f};
  s.temp_c = 20.0f + 0.5f * static_cast<float>(k);
  return s;
}

// FMTs, the device id parameters, `instances` IMU instances with `n`
// samples each, interleaved as the logger writes them, and a GPS message
// every 10 samples.
DataflashWriter ImuLog(int instances, int n) {
  DataflashWriter w;
  w.Format(kDataflashParmId, "PARM", kDataflashParmFormat, kDataflashParmLabels);
  w.Format(kGpsId, "GPS", "QBBIHBcLLeffffB",
           "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U");
  w.Format(kDataflashImuId, "IMU", kDataflashImuFormat, kDataflashImuLabels);
  for (int i = 0; i < instances; ++i) {
    const std::string n1 = i == 0 ? "" : std::to_string(i + 1);
    w.Message(kDataflashParmId,
              DataflashParmFields(0, "INS_ACC" + n1 + "_ID", static_cast<float>(1000 + i)));
    w.Message(kDataflashParmId,
              DataflashParmFields(0, "INS_GYR" + n1 + "_ID", static_cast<float>(2000 + i)));
  }
  for (int k = 0; k < n; ++k) {
    for (int i = 0; i < instances; ++i)
      w.Message(kDataflashImuId, DataflashImuFields(Sample(i, k)));
    if (k % 10 == 0) w.Message(kGpsId, std::string(48, '\1'));
  }
  return w;
}

std::vector<DataflashSample> ReadAll(const std::string& path, DataflashReaderOptions o = {}) {
  DataflashReader reader(path, o);
  std::vector<DataflashSample> out;
  DataflashSample s;
  while (reader.Next(&s)) out.push_back(s);
  return out;
}

void ExpectSample(const DataflashSample& s, int instance, int k, bool temp = true) {
  const DataflashImuSample e = Sample(instance, k);
  EXPECT_EQ(s.instance, instance);
  EXPECT_EQ(s.time_us, e.time_us);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(s.gyro[i], e.gyro[i]);
    EXPECT_EQ(s.accel[i], e.accel[i]);
  }
  EXPECT_EQ(s.has_temp, temp);
  if (temp) {
    EXPECT_EQ(s.temp_c, e.temp_c);
  }
}

std::string Write(const TempDir& dir, const std::string& name, const std::string& bytes) {
  const std::string path = (dir.path() / name).string();
  WriteFileAtomic(path, bytes);
  return path;
}

TEST(DataflashReader, MultiInstance) {
  TempDir dir;
  const std::string path = Write(dir, "multi.bin", ImuLog(3, 1500).bytes());
  EXPECT_TRUE(IsDataflashFile(path));
  // The smallest chunks (4 KiB; the file has 250 kB): messages cross chunk ends.
  DataflashReaderOptions o;
  o.chunk_bytes = 4096;
  const std::vector<DataflashSample> all = ReadAll(path, o);
  ASSERT_EQ(all.size(), 4500u);
  for (int k = 0; k < 1500; ++k) {
    for (int i = 0; i < 3; ++i) ExpectSample(all[static_cast<size_t>(3 * k + i)], i, k);
  }
  const DataflashScan scan = ScanDataflash(path, o);
  ASSERT_EQ(scan.instances.size(), 3u);
  for (int i = 0; i < 3; ++i) {
    const DataflashInstance& in = scan.instances[static_cast<size_t>(i)];
    EXPECT_EQ(in.instance, i);
    EXPECT_EQ(in.samples, 1500);
    EXPECT_EQ(in.accel_id, 1000u + static_cast<uint32_t>(i));
    EXPECT_EQ(in.gyro_id, 2000u + static_cast<uint32_t>(i));
    EXPECT_EQ(in.first_time_us, Sample(i, 0).time_us);
    EXPECT_EQ(in.last_time_us, Sample(i, 1499).time_us);
  }
  EXPECT_FALSE(scan.damage.has_value());
  o.only_instance = 1;
  const std::vector<DataflashSample> one = ReadAll(path, o);
  ASSERT_EQ(one.size(), 1500u);
  ExpectSample(one[7], 1, 7);
}

// ArduPilot 3.x: IMU, IMU2, IMU3 without I (the instance is the name's), and
// an older one still with TimeMS and no temperature.
TEST(DataflashReader, OlderImuFormats) {
  DataflashWriter w;
  const char* names[3] = {"IMU", "IMU2", "IMU3"};
  for (uint8_t i = 0; i < 3; ++i) {
    w.Format(static_cast<uint8_t>(kOldImuId + i), names[i], "QffffffIIfBBHH",
             "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz");
  }
  w.Format(kOldImuId + 3, "IMU", "Iffffff", "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ");
  for (int k = 0; k < 3; ++k) {
    for (int i = 0; i < 3; ++i) {
      std::string f = DataflashImuFields(Sample(i, k));
      f.erase(8, 1);  // no I
      w.Message(static_cast<uint8_t>(kOldImuId + i), f);
    }
  }
  const DataflashImuSample e = Sample(0, 4);
  std::string f;
  PutLe<uint32_t>(&f, 4321);
  for (float v : e.gyro) PutLe<float>(&f, v);
  for (float v : e.accel) PutLe<float>(&f, v);
  w.Message(kOldImuId + 3, f);
  TempDir dir;
  const std::vector<DataflashSample> all = ReadAll(Write(dir, "old.bin", w.bytes()));
  ASSERT_EQ(all.size(), 10u);
  for (int k = 0; k < 3; ++k) {
    for (int i = 0; i < 3; ++i) ExpectSample(all[static_cast<size_t>(3 * k + i)], i, k);
  }
  EXPECT_EQ(all[9].time_us, 4321000u);
  EXPECT_FALSE(all[9].has_temp);
  EXPECT_EQ(all[9].accel[2], e.accel[2]);
  EXPECT_EQ(all[9].gyro[0], e.gyro[0]);
}

// The fields are found by their labels, in any order and type.
TEST(DataflashReader, FieldsByLabel) {
  DataflashWriter w;
  w.Format(kDataflashImuId, "IMU", "BHQfffdfffh", "I,X1,TimeUS,AccX,AccY,AccZ,T,GyrX,GyrY,GyrZ,X2");
  const DataflashImuSample e = Sample(2, 5);
  std::string f;
  PutLe<uint8_t>(&f, 2);
  PutLe<uint16_t>(&f, 7);
  PutLe<uint64_t>(&f, e.time_us);
  for (float v : e.accel) PutLe<float>(&f, v);
  PutLe<double>(&f, e.temp_c);
  for (float v : e.gyro) PutLe<float>(&f, v);
  PutLe<int16_t>(&f, -3);
  w.Message(kDataflashImuId, f);
  TempDir dir;
  const std::vector<DataflashSample> all = ReadAll(Write(dir, "order.bin", w.bytes()));
  ASSERT_EQ(all.size(), 1u);
  ExpectSample(all[0], 2, 5);
}

// FMTU gives the IMU fields' units (UNIT) and multipliers (MULT, applied).
TEST(DataflashReader, FormatUnitsAndMultipliers) {
  DataflashWriter w;
  w.Format(kUnitId, "UNIT", "QbZ", "TimeUS,Id,Label");
  w.Format(kMultId, "MULT", "Qbd", "TimeUS,Id,Mult");
  w.Format(kFmtuId, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds");
  w.Format(kDataflashImuId, "IMU", kDataflashImuFormat, kDataflashImuLabels);
  const auto unit = [&](char id, const char* label) {
    std::string f;
    PutLe<uint64_t>(&f, 0);
    f.push_back(id);
    w.Message(kUnitId, f + FixedField(label, 64));
  };
  const auto mult = [&](char id, double m) {
    std::string f;
    PutLe<uint64_t>(&f, 0);
    f.push_back(id);
    PutLe<double>(&f, m);
    w.Message(kMultId, f);
  };
  unit('o', "m/s/s");
  unit('k', "deg/s");
  unit('O', "degC");
  mult('0', 1);
  mult('C', 1e-3);
  std::string fmtu;
  PutLe<uint64_t>(&fmtu, 0);
  PutLe<uint8_t>(&fmtu, kDataflashImuId);
  w.Message(kFmtuId, fmtu + FixedField("s#kkkooo--O--zz", 16) + FixedField("F-CCC000-----00", 16));
  w.Message(kDataflashImuId, DataflashImuFields(Sample(0, 3)));
  TempDir dir;
  const std::string path = Write(dir, "units.bin", w.bytes());
  DataflashReader reader(path, {});
  DataflashSample s;
  ASSERT_TRUE(reader.Next(&s));
  const DataflashImuSample e = Sample(0, 3);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(s.accel[i], e.accel[i]);
    EXPECT_EQ(s.gyro[i], static_cast<double>(e.gyro[i]) * 1e-3);
  }
  EXPECT_EQ(reader.imu_units().accel, "m/s/s");
  EXPECT_EQ(reader.imu_units().gyro, "deg/s");
  EXPECT_EQ(reader.imu_units().temp, "degC");
}

TEST(DataflashReader, CutFileNamesTheOffset) {
  DataflashWriter w = ImuLog(2, 10);
  const size_t at = w.size();
  w.Message(kDataflashImuId, DataflashImuFields(Sample(0, 10)));
  w.mutable_bytes().resize(w.size() - 5);
  TempDir dir;
  const std::string path = Write(dir, "cut.bin", w.bytes());
  const std::string msg = ExpectError([&] { ReadAll(path); }, ErrorKind::kInput,
                                      {"damaged DataFlash log at byte offset " + std::to_string(at),
                                       "ends inside a message of type IMU", "--bad-rows skip"});
  EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
  EXPECT_EQ(msg.find("NO ERROR"), std::string::npos) << msg;
  // stop_at_damage: the samples before it, and the damage.
  DataflashReaderOptions o;
  o.stop_at_damage = true;
  DataflashReader reader(path, o);
  DataflashSample s;
  int n = 0;
  while (reader.Next(&s)) ++n;
  EXPECT_EQ(n, 20);
  ASSERT_TRUE(reader.damage().has_value());
  EXPECT_NE(reader.damage()->message().find("byte offset " + std::to_string(at)),
            std::string::npos);
}

TEST(DataflashReader, DamageNamesTheOffset) {
  struct Case {
    const char* name;
    std::string bytes;
    const char* what;
    bool at_end = false;  // nothing after it
  };
  std::string fmt_bytes;
  {
    DataflashWriter f;
    f.Format(40, "XYZ", "Qf", "TimeUS,V");
    fmt_bytes = f.bytes().substr(89);
    fmt_bytes[4] = 20;  // length 20, the format has 3 + 12
  }
  std::string no_acc;
  {
    DataflashWriter f;
    f.Format(41, "IMU", "Qfff", "TimeUS,GyrX,GyrY,GyrZ");
    no_acc = f.bytes().substr(89);
  }
  const Case cases[] = {
      {"garbage run", std::string(7, '\0'), "bytes 00 00 where a message header (A3 95)"},
      {"unknown id", "\xA3\x95\xC8" + std::string(20, '\0'), "message type 200 before its FMT"},
      {"cut header", "\xA3", "ends inside a message header", true},
      {"FMT length", fmt_bytes, "length 20 does not fit format 'Qf' (15 bytes)"},
      {"IMU without Acc", no_acc, "has no TimeUS, GyrX..GyrZ and AccX..AccZ"},
      // A name from the file is shown on one line.
      {"name with a line break",
       "\xA3\x95\x80\x2A\x02"
       "A\nB" +
           std::string(81, '\0'),
       "FMT of 'A B' (type 42) has length 2"},
  };
  TempDir dir;
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    DataflashWriter w = ImuLog(1, 5);
    const size_t at = w.size();
    w.mutable_bytes() += c.bytes;
    if (!c.at_end) w.Message(kDataflashImuId, DataflashImuFields(Sample(0, 5)));
    const std::string path = Write(dir, "damaged.bin", w.bytes());
    const std::string msg = ExpectError([&] { ReadAll(path); }, ErrorKind::kInput,
                                        {"byte offset " + std::to_string(at), c.what});
    EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
    EXPECT_EQ(msg.find("NO ERROR"), std::string::npos) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
}

TEST(DataflashReader, NotDataflash) {
  TempDir dir;
  const std::string text = Write(dir, "a.bin", "t,temp_c\n1,2\n");
  EXPECT_FALSE(IsDataflashFile(text));
  const std::string msg =
      ExpectError([&] { DataflashReader r(text, {}); }, ErrorKind::kInput, {"not a DataFlash log"});
  EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
  // An IMU message first, without the FMT of FMT before it, is not one either.
  EXPECT_FALSE(
      IsDataflashFile(Write(dir, "b.bin", "\xA3\x95\xAC" + DataflashImuFields(Sample(0, 0)))));
}

// ---------------------------------------------------------------- through ingest
// A simulated sweep a binary log can hold: SI, no pose nor chamber column.
SimulateOptions BinarySweep(std::vector<double> setpoints_c) {
  SimulateOptions so;
  so.si_units = true;
  so.pose_column = false;
  so.chamber_column = false;
  so.chamber.setpoints_c = std::move(setpoints_c);
  return so;
}

// `chambercal simulate --format dataflash`, --format ulog and the same sweep
// as CSV (SI, no pose column) give the same plateaus to float precision
// (ExpectSamePlateausToFloat says why); the DataFlash log's device ids and
// IMU instance reach the artifact.
TEST(DataflashIngest, SimulatedSweepAsDataflashUlogAndCsv) {
  TempDir dir;
  SimulateOptions so = BinarySweep({10, 40});
  const std::string csv_dir = (dir.path() / "csv").string(),
                    ulog_dir = (dir.path() / "ulog").string(),
                    df_dir = (dir.path() / "df").string();
  Simulate(so, csv_dir);
  so.ulog_device_id = 3670050;
  so.format = LogFormat::kUlog;
  Simulate(so, ulog_dir);
  so.format = LogFormat::kDataflash;
  Simulate(so, df_dir);
  const std::string plan = csv_dir + "/plan.csv";
  const PlateausArtifact c = Ingest(IngestOptions{}, {csv_dir + "/log.csv"}, plan, nullptr);
  const PlateausArtifact u = Ingest(IngestOptions{}, {ulog_dir + "/log.ulg"}, plan, nullptr);
  const PlateausArtifact d = Ingest(IngestOptions{}, {df_dir + "/log.bin"}, plan, nullptr);
  EXPECT_EQ(d.device_ids[0], 3670050u);
  EXPECT_EQ(d.device_ids[1], 3670050u);
  EXPECT_EQ(d.imu_instance, 0);
  EXPECT_EQ(c.imu_instance, -1);
  EXPECT_EQ(d.units[0], "m/s^2");
  EXPECT_EQ(d.units[1], "rad/s");
  testing::ExpectSamePlateausToFloat(d, c);
  testing::ExpectSamePlateausToFloat(d, u);
  const std::string text = FormatPlateaus(d);
  EXPECT_NE(text.find("\"imu_instance\": 0"), std::string::npos);
  EXPECT_EQ(ParsePlateaus(text, "d.json").imu_instance, 0);
}

TEST(DataflashIngest, ChoosesTheInstance) {
  TempDir dir;
  const std::string path = Write(dir, "three.bin", ImuLog(3, 20).bytes());
  IngestOptions o;
  const std::string msg =
      ExpectError([&] { Ingest(o, {path}, "", nullptr); }, ErrorKind::kInput,
                  {"DataFlash log has 3 IMU instances",
                   "IMU instance 2 (device id 1002, 20 samples)", "--instance"});
  EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
  o.ulog_device_id = 1005;
  const std::string none = ExpectError([&] { Ingest(o, {path}, "", nullptr); }, ErrorKind::kInput,
                                       {"DataFlash log has no IMU device id 1005"});
  EXPECT_EQ(none.find("MISSING"), std::string::npos) << none;
  o.ulog_device_id = 0;
  o.ulog_instance = 3;
  const std::string three = ExpectError([&] { Ingest(o, {path}, "", nullptr); }, ErrorKind::kInput,
                                        {"has no IMU instance 3"});
  EXPECT_EQ(three.find("MISSING"), std::string::npos) << three;
}

// A cut file: an error naming the offset; under --bad-rows skip the rows
// before it are kept and the damage is listed once.
TEST(DataflashIngest, CutFile) {
  TempDir dir;
  SimulateOptions so = BinarySweep({20});
  so.format = LogFormat::kDataflash;
  Simulate(so, dir.path().string());
  const std::string path = (dir.path() / "log.bin").string();
  std::string bytes = testing::ReadText(path);
  constexpr size_t kImuBytes = 54;                   // 3 + the fields of QBffffffIIfBBHH
  constexpr size_t kFmtBytes = 89, kParmBytes = 35;  // 3 + QNff
  const size_t samples = (bytes.size() - 3 * kFmtBytes - 2 * kParmBytes) / kImuBytes;
  bytes.resize(bytes.size() - 100);  // the last message and 46 bytes of the one before it
  Write(dir, "log.bin", bytes);
  IngestOptions o;
  const std::string msg =
      ExpectError([&] { Ingest(o, {path}, "", nullptr); }, ErrorKind::kInput,
                  {"damaged DataFlash log at byte offset", "ends inside a message of type IMU"});
  EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
  o.bad_rows = BadLines::kSkip;
  const PlateausArtifact a = Ingest(o, {path}, "", nullptr);
  EXPECT_EQ(a.summary.bad_rows.at("damaged_binary_log"), 1);
  ASSERT_EQ(a.summary.bad_rows_listed.size(), 1u);
  EXPECT_NE(a.summary.bad_rows_listed[0].message.find("byte offset"), std::string::npos);
  EXPECT_EQ(a.summary.rows_read, static_cast<long long>(samples) - 2);
}

}  // namespace
}  // namespace chambercal::ingest
