// ULog reader: the real PX4 log of shared/datasets/px4_ulog against the
// values PX4's own reader (pyulog) decodes from it, and files written here
// (multi-instance, nested formats, dropouts, appended data, cut and damaged
// files).
#include "ingest/ulog_reader.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <functional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "datasets/simulator.h"
#include "datasets/ulog_writer.h"
#include "ingest/binary_log_test_util.h"
#include "ingest/ingest.h"
#include "ingest/test_util.h"

namespace chambercal::ingest {
namespace {

using testing::ExpectError;
using testing::TempDir;

const std::string kSample =
    std::string(CHAMBERCAL_SHARED_DIR) + "/datasets/px4_ulog/sample_log_small.ulg";

// The reference table prints float32 values with at most 6 decimals (or
// their shortest repr): it differs from the decoded float by at most 5e-7.
constexpr double kTableTol = 6e-7;

std::vector<UlogSample> ReadAll(const std::string& path, UlogReaderOptions o = {}) {
  UlogReader reader(path, o);
  std::vector<UlogSample> out;
  UlogSample s;
  while (reader.Next(&s)) out.push_back(s);
  return out;
}

std::vector<UlogSample> Select(const std::vector<UlogSample>& all, UlogTopic topic, int multi) {
  std::vector<UlogSample> out;
  for (const UlogSample& s : all) {
    if (s.topic == topic && s.multi_id == multi) out.push_back(s);
  }
  return out;
}

struct Reference {
  UlogTopic topic;
  int multi_id;
  long long samples;
  uint32_t device_id;
  uint64_t first_us, last_us;
  double x, y, z, temp;
};

// shared/datasets/px4_ulog/README.md
const Reference kReference[] = {
    {UlogTopic::kAccel, 0, 6, 2424842, 21312085, 26312508, 0.641646, 0.333882, -9.797073, 40.16914},
    {UlogTopic::kAccel, 1, 6, 3670050, 21311183, 26311146, 0.349021, 0.335454, -9.909867,
     28.367332},
    {UlogTopic::kAccel, 2, 6, 2621474, 21311609, 26311684, 0.607529, 0.254982, -9.813634,
     29.626112},
    {UlogTopic::kGyro, 0, 6, 2424842, 21312030, 26312455, -0.048663, 0.00828, 0.032684, 40.16914},
    {UlogTopic::kGyro, 1, 6, 3670050, 21311176, 26311140, 0.016275, 0.002249, -0.005622, 28.367332},
    {UlogTopic::kGyro, 2, 6, 2621474, 21311601, 26311676, -0.006258, -0.019508, -0.004771,
     29.626112},
};

TEST(UlogRealLog, ReproducesPyulogTable) {
  if (!std::filesystem::exists(kSample)) GTEST_SKIP() << "no shared dataset at " << kSample;
  const std::vector<UlogSample> all = ReadAll(kSample);
  for (const Reference& r : kReference) {
    SCOPED_TRACE(std::string(UlogTopicName(r.topic)) + " " + std::to_string(r.multi_id));
    const std::vector<UlogSample> s = Select(all, r.topic, r.multi_id);
    ASSERT_EQ(static_cast<long long>(s.size()), r.samples);
    EXPECT_EQ(s.front().device_id, r.device_id);
    EXPECT_EQ(s.back().device_id, r.device_id);
    EXPECT_EQ(s.front().timestamp_us, r.first_us);
    EXPECT_EQ(s.back().timestamp_us, r.last_us);
    EXPECT_NEAR(s.back().xyz[0], r.x, kTableTol);
    EXPECT_NEAR(s.back().xyz[1], r.y, kTableTol);
    EXPECT_NEAR(s.back().xyz[2], r.z, kTableTol);
    ASSERT_TRUE(s.back().has_temp);
    EXPECT_NEAR(s.back().temp_c, r.temp, kTableTol);
  }
  const std::vector<UlogSample> a0 = Select(all, UlogTopic::kAccel, 0);
  EXPECT_NEAR(a0.front().xyz[0], 0.6821298, 6e-8);
  EXPECT_NEAR(a0.front().xyz[1], 0.2433380, 6e-8);
  EXPECT_NEAR(a0.front().xyz[2], -9.6969528, 6e-7);
  EXPECT_NEAR(a0.front().temp_c, 40.025372, 6e-7);
  const std::vector<UlogSample> g0 = Select(all, UlogTopic::kGyro, 0);
  EXPECT_NEAR(g0.front().xyz[0], -0.0413032, 6e-8);
  EXPECT_NEAR(g0.front().xyz[1], 0.0087158, 6e-8);
  EXPECT_NEAR(g0.front().xyz[2], 0.0291495, 6e-8);

  const std::vector<UlogSample> c = Select(all, UlogTopic::kCombined, 0);
  ASSERT_EQ(c.size(), 1298u);
  EXPECT_EQ(c.front().timestamp_us, 20326716u);
  EXPECT_EQ(c.back().timestamp_us, 26822868u);
  EXPECT_FALSE(c.front().has_temp);
  EXPECT_NEAR(c.front().gyro[0], 0.002968, kTableTol);
  EXPECT_NEAR(c.front().gyro[1], 0.003646, kTableTol);
  EXPECT_NEAR(c.front().gyro[2], 0.000942, kTableTol);
  EXPECT_NEAR(c.front().xyz[0], 0.001246, kTableTol);
  EXPECT_NEAR(c.front().xyz[1], -0.154345, kTableTol);
  EXPECT_NEAR(c.front().xyz[2], -9.634243, kTableTol);
}

TEST(UlogRealLog, ListsInstances) {
  if (!std::filesystem::exists(kSample)) GTEST_SKIP() << "no shared dataset at " << kSample;
  const std::vector<UlogInstance> list = ScanUlog(kSample).instances;
  ASSERT_EQ(list.size(), 7u);
  for (size_t i = 0; i < 6; ++i) {
    EXPECT_EQ(list[i].topic, kReference[i].topic);
    EXPECT_EQ(list[i].multi_id, kReference[i].multi_id);
    EXPECT_EQ(list[i].device_id, kReference[i].device_id);
    EXPECT_EQ(list[i].samples, kReference[i].samples);
    EXPECT_EQ(list[i].first_timestamp_us, kReference[i].first_us);
    EXPECT_EQ(list[i].last_timestamp_us, kReference[i].last_us);
  }
  EXPECT_EQ(list[6].topic, UlogTopic::kCombined);
  EXPECT_EQ(list[6].samples, 1298);
  UlogReader reader(kSample, {});
  UlogSample s;
  while (reader.Next(&s)) {
  }
  EXPECT_EQ(reader.info().at("sys_name"), "PX4");
  EXPECT_EQ(reader.info().at("ver_hw"), "CUBEPILOT_CUBEORANGE");
}

// ---------------------------------------------------------------- files written here
// A sample of instance `multi` at step `k` (values that tell instances and
// steps apart; floats exact in binary).
UlogImuSample Sample(int multi, int k, bool gyro) {
  UlogImuSample s;
  s.timestamp_sample_us = 1000000 + 2500 * static_cast<uint64_t>(k) + 7 * multi;
  s.timestamp_us = s.timestamp_sample_us + 40 + (gyro ? 5 : 0);
  s.device_id = 1000 + static_cast<uint32_t>(multi);
  s.x = static_cast<float>(k) + 0.25f * static_cast<float>(multi);
  s.y = gyro ? -0.5f : 0.5f;
  s.z = gyro ? 0.125f : -9.75f;
  s.temperature = 20.0f + 0.5f * static_cast<float>(k);
  return s;
}

// Formats, info, a parameter and `instances` accel + gyro instances, with
// `n` samples each, interleaved as the logger writes them.
UlogWriter ImuLog(int instances, int n) {
  UlogWriter w(123456);
  w.Info("char[3] sys_name", "PX4");
  w.Format(kUlogSensorAccelFormat);
  w.Format(kUlogSensorGyroFormat);
  w.Format("vehicle_status:uint64_t timestamp;uint8_t arming_state;uint8_t[7] _padding0;");
  w.Parameter("float CAL_ACC0_XOFF", std::string(4, '\0'));
  for (int m = 0; m < instances; ++m) {
    w.AddLogged(static_cast<uint16_t>(2 * m), static_cast<uint8_t>(m), "sensor_accel");
    w.AddLogged(static_cast<uint16_t>(2 * m + 1), static_cast<uint8_t>(m), "sensor_gyro");
  }
  w.AddLogged(50, 0, "vehicle_status");
  for (int k = 0; k < n; ++k) {
    for (int m = 0; m < instances; ++m) {
      w.Data(static_cast<uint16_t>(2 * m), UlogImuPayload(Sample(m, k, false)));
      w.Data(static_cast<uint16_t>(2 * m + 1), UlogImuPayload(Sample(m, k, true)));
    }
    if (k % 10 == 0) w.Data(50, std::string(9, '\1'));  // trailing padding left out
    if (k % 25 == 0) w.Sync();
  }
  return w;
}

void ExpectSample(const UlogSample& s, int multi, int k, bool gyro) {
  const UlogImuSample e = Sample(multi, k, gyro);
  EXPECT_EQ(s.topic, gyro ? UlogTopic::kGyro : UlogTopic::kAccel);
  EXPECT_EQ(s.multi_id, multi);
  EXPECT_EQ(s.timestamp_us, e.timestamp_us);
  EXPECT_EQ(s.sample_us, e.timestamp_sample_us);
  EXPECT_EQ(s.device_id, e.device_id);
  EXPECT_EQ(s.xyz[0], e.x);
  EXPECT_EQ(s.xyz[1], e.y);
  EXPECT_EQ(s.xyz[2], e.z);
  EXPECT_EQ(s.temp_c, e.temperature);
}

std::string Write(const TempDir& dir, const std::string& name, const std::string& bytes) {
  const std::string path = (dir.path() / name).string();
  WriteUlogFile(path, bytes);
  return path;
}

TEST(UlogReader, MultiInstance) {
  TempDir dir;
  const std::string path = Write(dir, "multi.ulg", ImuLog(3, 1500).bytes());
  // The smallest chunks (4 KiB; the file has 280 kB): messages cross
  // chunk ends.
  UlogReaderOptions o;
  o.chunk_bytes = 1;
  const std::vector<UlogSample> all = ReadAll(path, o);
  ASSERT_EQ(all.size(), 3u * 2 * 1500);
  for (int m = 0; m < 3; ++m) {
    for (bool gyro : {false, true}) {
      const auto s = Select(all, gyro ? UlogTopic::kGyro : UlogTopic::kAccel, m);
      ASSERT_EQ(s.size(), 1500u);
      for (int k = 0; k < 1500; ++k) ExpectSample(s[static_cast<size_t>(k)], m, k, gyro);
    }
  }
  const std::vector<UlogInstance> list = ScanUlog(path).instances;
  ASSERT_EQ(list.size(), 6u);
  EXPECT_EQ(list[2].topic, UlogTopic::kAccel);
  EXPECT_EQ(list[2].multi_id, 2);
  EXPECT_EQ(list[2].device_id, 1002u);
  EXPECT_EQ(list[2].samples, 1500);
  EXPECT_EQ(list[3].topic, UlogTopic::kGyro);
}

// A nested type (defined after the topic that uses it) and arrays before x:
// the offsets must count the nested format's full size.
TEST(UlogReader, NestedFormats) {
  UlogWriter w(0);
  w.Format(
      "sensor_gyro:uint64_t timestamp;inner_t[2] inner;double[2] spare;float x;float y;"
      "float z;uint32_t device_id;");
  w.Format("inner_t:uint16_t a;deeper_t d;uint8_t[3] b;uint8_t _padding0;");
  w.Format("deeper_t:int8_t[5] c;");
  w.AddLogged(7, 1, "sensor_gyro");
  // 8 + 2 * (2 + 5 + 3 + 1) + 16 = 46 bytes before x.
  std::string d(46, '\x5a');
  const uint64_t t = 777;
  std::memcpy(d.data(), &t, 8);
  for (float v : {1.5f, -2.25f, 3.0f}) d.append(reinterpret_cast<const char*>(&v), 4);
  const uint32_t id = 99;
  d.append(reinterpret_cast<const char*>(&id), 4);
  w.Data(7, d);
  TempDir dir;
  const auto all = ReadAll(Write(dir, "nested.ulg", w.bytes()));
  ASSERT_EQ(all.size(), 1u);
  EXPECT_EQ(all[0].topic, UlogTopic::kGyro);
  EXPECT_EQ(all[0].multi_id, 1);
  EXPECT_EQ(all[0].timestamp_us, 777u);
  EXPECT_EQ(all[0].sample_us, 777u);  // no timestamp_sample: the timestamp
  EXPECT_EQ(all[0].xyz[0], 1.5);
  EXPECT_EQ(all[0].xyz[1], -2.25);
  EXPECT_EQ(all[0].xyz[2], 3.0);
  EXPECT_EQ(all[0].device_id, 99u);
  EXPECT_FALSE(all[0].has_temp);
}

// A message larger than the chunk (4 KiB) grows the buffer.
TEST(UlogReader, MessageLargerThanChunk) {
  UlogWriter w = ImuLog(1, 3);
  w.Format("big_t:uint64_t timestamp;uint8_t[60000] blob;");
  w.AddLogged(60, 0, "big_t");
  w.Data(60, std::string(60008, '\7'));
  w.Data(0, UlogImuPayload(Sample(0, 3, false)));
  TempDir dir;
  UlogReaderOptions o;
  o.chunk_bytes = 4096;
  const auto all = ReadAll(Write(dir, "big.ulg", w.bytes()), o);
  ASSERT_EQ(all.size(), 7u);
  ExpectSample(all.back(), 0, 3, false);
}

TEST(UlogReader, RecursiveFormatIsDamage) {
  UlogWriter w(0);
  w.Format("sensor_accel:uint64_t timestamp;loop_t l;float x;float y;float z;");
  w.Format("loop_t:loop_t again;");
  const size_t at = w.size();
  w.AddLogged(0, 0, "sensor_accel");
  TempDir dir;
  const std::string path = Write(dir, "loop.ulg", w.bytes());
  const std::string msg = ExpectError([&] { ReadAll(path); }, ErrorKind::kInput,
                                      {"byte offset " + std::to_string(at), "nests itself"});
  EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
  EXPECT_EQ(msg.find("NO ERROR"), std::string::npos) << msg;
}

TEST(UlogReader, DropoutsAndInfo) {
  UlogWriter w = ImuLog(1, 10);
  w.Dropout(120);
  w.Logged(6, 5, "sensor timeout");
  w.Data(0, UlogImuPayload(Sample(0, 10, false)));
  w.Dropout(30);
  TempDir dir;
  UlogReader reader(Write(dir, "dropout.ulg", w.bytes()), {});
  UlogSample s;
  int n = 0;
  while (reader.Next(&s)) ++n;
  EXPECT_EQ(n, 21);
  EXPECT_EQ(reader.dropouts(), 2);
  EXPECT_EQ(reader.dropout_ms(), 150);
  EXPECT_EQ(reader.info().at("sys_name"), "PX4");
}

// The logger stopped inside a message; data appended after it (its offset
// in the flag bits) continues the log. The cut message is left out.
TEST(UlogReader, AppendedData) {
  UlogWriter w = ImuLog(1, 10);
  w.Data(0, UlogImuPayload(Sample(0, 10, false)));
  w.mutable_bytes().resize(w.size() - 20);  // cut inside the last message
  w.SetAppended(0);
  w.Data(0, UlogImuPayload(Sample(0, 11, false)));
  w.Data(1, UlogImuPayload(Sample(0, 11, true)));
  w.SetAppended(1);  // a second part starting right where the first ends
  w.Data(0, UlogImuPayload(Sample(0, 12, false)));
  TempDir dir;
  UlogReader reader(Write(dir, "appended.ulg", w.bytes()), {});
  std::vector<UlogSample> all;
  UlogSample s;
  while (reader.Next(&s)) all.push_back(s);
  const auto accel = Select(all, UlogTopic::kAccel, 0);
  ASSERT_EQ(accel.size(), 12u);
  for (int k = 0; k < 10; ++k) ExpectSample(accel[static_cast<size_t>(k)], 0, k, false);
  ExpectSample(accel[10], 0, 11, false);
  ExpectSample(accel[11], 0, 12, false);
  EXPECT_EQ(Select(all, UlogTopic::kGyro, 0).size(), 11u);
  EXPECT_EQ(reader.appended_parts(), 2);
  EXPECT_EQ(reader.cut_messages(), 1);
}

TEST(UlogReader, CutFileNamesTheOffset) {
  UlogWriter w = ImuLog(2, 10);
  const size_t at = w.size();
  w.Data(0, UlogImuPayload(Sample(0, 10, false)));
  w.mutable_bytes().resize(w.size() - 5);
  TempDir dir;
  const std::string path = Write(dir, "cut.ulg", w.bytes());
  const std::string msg = ExpectError([&] { ReadAll(path); }, ErrorKind::kInput,
                                      {"byte offset " + std::to_string(at), "ends inside"});
  EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
  EXPECT_EQ(msg.find("NO ERROR"), std::string::npos) << msg;
  // stop_at_damage: the samples before it, and the damage.
  UlogReaderOptions o;
  o.stop_at_damage = true;
  UlogReader reader(path, o);
  UlogSample s;
  int n = 0;
  while (reader.Next(&s)) ++n;
  EXPECT_EQ(n, 40);
  ASSERT_TRUE(reader.damage().has_value());
  EXPECT_NE(reader.damage()->message().find("byte offset " + std::to_string(at)),
            std::string::npos);
}

TEST(UlogReader, DamageNamesTheOffset) {
  struct Case {
    const char* name;
    std::function<void(UlogWriter*)> damage;
    const char* what;
  };
  const Case cases[] = {
      {"unknown type", [](UlogWriter* w) { w->Message('Z', "xx"); }, "unknown message type"},
      {"short data", [](UlogWriter* w) { w->Data(0, std::string(43, '\0')); }, "43 bytes"},
      {"long data", [](UlogWriter* w) { w->Data(0, std::string(49, '\0')); }, "49 bytes"},
      {"never added", [](UlogWriter* w) { w->Data(9, std::string(44, '\0')); }, "never added"},
      {"removed",
       [](UlogWriter* w) {
         w->Remove(0);
         w->Data(0, std::string(44, '\0'));
       },
       "never added"},
      {"bad sync", [](UlogWriter* w) { w->Message('S', std::string(8, '\0')); }, "sync"},
      {"flag bits later", [](UlogWriter* w) { w->Message('B', std::string(40, '\0')); },
       "flag bits"},
      {"unknown format", [](UlogWriter* w) { w->AddLogged(9, 0, "nope"); }, "no format"},
      // A name from the file is shown on one line.
      {"name with a line break", [](UlogWriter* w) { w->AddLogged(9, 0, "no\npe"); }, "'no pe'"},
  };
  TempDir dir;
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    UlogWriter w = ImuLog(1, 5);
    const size_t at = w.size();
    // "removed": the damage is the data message after the remove message.
    c.damage(&w);
    const size_t damage_at = std::string(c.name) == "removed" ? at + 5 : at;
    const std::string path = Write(dir, "damaged.ulg", w.bytes());
    const std::string msg = ExpectError([&] { ReadAll(path); }, ErrorKind::kInput,
                                        {"byte offset " + std::to_string(damage_at), c.what});
    EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
    EXPECT_EQ(msg.find("NO ERROR"), std::string::npos) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
}

TEST(UlogReader, NotUlogAndUnknownFlags) {
  TempDir dir;
  const std::string text = Write(dir, "a.ulg", "t,temp_c\n1,2\n");
  EXPECT_FALSE(IsUlogFile(text));
  EXPECT_NE(ExpectError([&] { UlogReader r(text, {}); }, ErrorKind::kInput, {"not a ULog"})
                .find("not a ULog"),
            std::string::npos);
  UlogWriter w(0);
  w.mutable_bytes()[16 + 3 + 8] = 2;  // an incompat flag this reader does not know
  const std::string path = Write(dir, "flags.ulg", w.bytes());
  EXPECT_TRUE(IsUlogFile(path));
  const std::string msg =
      ExpectError([&] { ReadAll(path); }, ErrorKind::kInput, {"incompatible flags"});
  EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
}

// ---------------------------------------------------------------- through ingest
// A chamber sweep without pose ids (static intervals detected) as a ULog
// file (one IMU instance, accel and gyro with one timestamp_sample) and as
// CSV with the same numbers: the floats the ULog holds, printed with 17
// digits, so that both give the reader the same doubles.
struct TwinLogs {
  std::string ulog, csv;
};

TwinLogs WriteTwinLogs(const TempDir& dir, uint32_t device_id, bool combined = false) {
  testing::SweepOptions so;
  so.pose_column = false;
  so.chamber_column = false;
  std::istringstream in(testing::MakeSweep(so));
  std::string csv = "# accel_unit: m/s^2\n# gyro_unit: rad/s\nt,temp_c,ax,ay,az,gx,gy,gz\n";
  UlogWriter w(0);
  w.Format(kUlogSensorAccelFormat);
  w.Format(kUlogSensorGyroFormat);
  w.Format(kUlogSensorCombinedFormat);
  if (combined) {
    w.AddLogged(2, 0, "sensor_combined");
  } else {
    w.AddLogged(0, 0, "sensor_accel");
    w.AddLogged(1, 0, "sensor_gyro");
  }
  std::string line;
  long long i = 0;
  char buf[512];
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#' || line[0] == 't') continue;
    double v[8];
    if (std::sscanf(line.c_str(), "%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf", &v[0], &v[1], &v[2], &v[3],
                    &v[4], &v[5], &v[6], &v[7]) != 8) {
      throw std::runtime_error("MakeSweep line not read: " + line);
    }
    UlogImuSample a, g;
    a.timestamp_sample_us = g.timestamp_sample_us = static_cast<uint64_t>(i++) * 20000;
    a.timestamp_us = a.timestamp_sample_us + 300;
    g.timestamp_us = a.timestamp_sample_us + 250;
    a.device_id = g.device_id = device_id;
    a.temperature = g.temperature = static_cast<float>(v[1]);
    a.x = static_cast<float>(v[2] / so.accel_counts_per_mps2);
    a.y = static_cast<float>(v[3] / so.accel_counts_per_mps2);
    a.z = static_cast<float>(v[4] / so.accel_counts_per_mps2);
    g.x = static_cast<float>(v[5] / so.gyro_counts_per_rads);
    g.y = static_cast<float>(v[6] / so.gyro_counts_per_rads);
    g.z = static_cast<float>(v[7] / so.gyro_counts_per_rads);
    if (combined) {
      const float acc[3] = {a.x, a.y, a.z}, gyr[3] = {g.x, g.y, g.z};
      w.Data(2, UlogCombinedPayload(a.timestamp_sample_us, acc, gyr));
    } else {
      w.Data(1, UlogImuPayload(g));
      w.Data(0, UlogImuPayload(a));
    }
    std::snprintf(buf, sizeof(buf), "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n",
                  static_cast<double>(a.timestamp_sample_us) * 1e-6,
                  static_cast<double>(a.temperature), static_cast<double>(a.x),
                  static_cast<double>(a.y), static_cast<double>(a.z), static_cast<double>(g.x),
                  static_cast<double>(g.y), static_cast<double>(g.z));
    csv += buf;
  }
  TwinLogs out{(dir.path() / "sweep.ulg").string(), (dir.path() / "sweep.csv").string()};
  WriteUlogFile(out.ulog, w.bytes());
  testing::WriteText(out.csv, csv);
  return out;
}

// The same numbers give the same plateaus: everything but the file names,
// the metadata, the notes and the device ids is byte-identical.
TEST(UlogIngest, SameAsCsv) {
  TempDir dir;
  const TwinLogs logs = WriteTwinLogs(dir, 2424842);
  IngestOptions o;
  IngestStageSummary su, sc;
  PlateausArtifact u = Ingest(o, {logs.ulog}, "", &su);
  PlateausArtifact c = Ingest(o, {logs.csv}, "", &sc);
  EXPECT_EQ(u.device_ids[0], 2424842u);
  EXPECT_EQ(u.device_ids[1], 2424842u);
  EXPECT_EQ(c.device_ids[0], 0u);
  EXPECT_EQ(u.units[0], "m/s^2");
  EXPECT_EQ(u.units[1], "rad/s");
  EXPECT_EQ(u.summary.rows_read, sc.rows_read);
  EXPECT_EQ(u.summary.rejected.count("unmatched_timestamp"), 0u);
  EXPECT_GE(u.plateaus.size(), 2u);
  EXPECT_NE(FormatPlateaus(u).find("\"device_ids\""), std::string::npos);
  for (PlateausArtifact* a : {&u, &c}) {
    a->summary.files.clear();
    a->summary.notes.clear();
    a->metadata.clear();
    a->device_ids = {0, 0};
  }
  EXPECT_EQ(FormatPlateaus(u), FormatPlateaus(c));
}

// Without sensor_accel and sensor_gyro, sensor_combined gives the rows
// (no temperature: one plateau over the whole log, as an imu_tk pair).
TEST(UlogIngest, SensorCombinedFallback) {
  TempDir dir;
  const TwinLogs logs = WriteTwinLogs(dir, 0, /*combined=*/true);
  IngestStageSummary s;
  const PlateausArtifact a = Ingest(IngestOptions{}, {logs.ulog}, "", &s);
  IngestStageSummary sc;
  const PlateausArtifact c = Ingest(IngestOptions{}, {logs.csv}, "", &sc);
  EXPECT_EQ(a.summary.rows_read, c.summary.rows_read);
  EXPECT_EQ(a.plateaus.size(), 1u);
  EXPECT_EQ(a.device_ids[0], 0u);
  bool noted = false;
  for (const std::string& n : a.summary.notes)
    noted |= n.find("sensor_combined") != std::string::npos;
  EXPECT_TRUE(noted);
}

// `chambercal simulate --format ulog` and the same sweep as CSV (SI, no pose
// column) give the same plateaus to float precision (ExpectSamePlateausToFloat
// says why).
TEST(UlogIngest, SimulatedSweepAsUlogAndCsv) {
  TempDir dir;
  SimulateOptions so;
  so.si_units = true;
  so.pose_column = false;
  so.chamber_column = false;
  so.chamber.setpoints_c = {10, 40};
  const std::string csv_dir = (dir.path() / "csv").string(),
                    ulog_dir = (dir.path() / "ulog").string();
  Simulate(so, csv_dir);
  so.format = LogFormat::kUlog;
  so.ulog_device_id = 3670050;
  Simulate(so, ulog_dir);
  const std::string plan = csv_dir + "/plan.csv";
  const PlateausArtifact c = Ingest(IngestOptions{}, {csv_dir + "/log.csv"}, plan, nullptr);
  const PlateausArtifact u = Ingest(IngestOptions{}, {ulog_dir + "/log.ulg"}, plan, nullptr);
  EXPECT_EQ(u.device_ids[0], 3670050u);
  testing::ExpectSamePlateausToFloat(u, c);
}

// A time that goes back is an error naming the message's byte offset.
TEST(UlogIngest, TimeGoingBackNamesTheOffset) {
  UlogWriter w = ImuLog(1, 30);
  const size_t at = w.size();
  w.Data(0, UlogImuPayload(Sample(0, 5, false)));
  TempDir dir;
  const std::string path = Write(dir, "back.ulg", w.bytes());
  const std::string msg =
      ExpectError([&] { Ingest(IngestOptions{}, {path}, "", nullptr); }, ErrorKind::kInput,
                  {"time does not increase", "at byte offset " + std::to_string(at)});
  EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
  EXPECT_EQ(msg.find("NO ERROR"), std::string::npos) << msg;
}

TEST(UlogIngest, ChoosesTheInstance) {
  TempDir dir;
  const std::string path = Write(dir, "three.ulg", ImuLog(3, 20).bytes());
  IngestOptions o;
  const std::string msg = ExpectError([&] { Ingest(o, {path}, "", nullptr); }, ErrorKind::kInput,
                                      {"3 IMU instances",
                                       "sensor_accel instance 2 (device id 1002, "
                                       "20 samples)",
                                       "--instance"});
  EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
  o.ulog_device_id = 1005;
  const std::string none = ExpectError([&] { Ingest(o, {path}, "", nullptr); }, ErrorKind::kInput,
                                       {"no sensor_accel device id 1005"});
  EXPECT_EQ(none.find("MISSING"), std::string::npos) << none;
}

// A cut file: an error naming the offset; under --bad-rows skip the rows
// before it are kept and the damage is listed once.
TEST(UlogIngest, CutFile) {
  TempDir dir;
  const TwinLogs logs = WriteTwinLogs(dir, 7);
  std::string bytes = testing::ReadText(logs.ulog);
  const long long cut = static_cast<long long>(bytes.size()) - 100;
  bytes.resize(static_cast<size_t>(cut));
  WriteUlogFile(logs.ulog, bytes);
  IngestOptions o;
  const std::string msg =
      ExpectError([&] { Ingest(o, {logs.ulog}, "", nullptr); }, ErrorKind::kInput,
                  {"damaged ULog file at byte offset", "ends inside a message", "--bad-rows skip"});
  EXPECT_EQ(msg.find("MISSING"), std::string::npos) << msg;
  o.bad_rows = BadLines::kSkip;
  IngestStageSummary s;
  const PlateausArtifact a = Ingest(o, {logs.ulog}, "", &s);
  EXPECT_EQ(a.summary.bad_rows.at("damaged_binary_log"), 1);
  ASSERT_EQ(a.summary.bad_rows_listed.size(), 1u);
  EXPECT_NE(a.summary.bad_rows_listed[0].message.find("byte offset"), std::string::npos);
  // 100 bytes cut: the last two messages (47 bytes each: gyro, accel) and
  // the end of the accel message before them, so the last two samples of
  // the accelerometer are gone (the gyro's second last is unmatched).
  IngestStageSummary full;
  Ingest(IngestOptions{}, {logs.csv}, "", &full);
  EXPECT_GE(a.summary.rows_read, full.rows_read - 2);
  EXPECT_LT(a.summary.rows_read, full.rows_read);
}

}  // namespace
}  // namespace chambercal::ingest
