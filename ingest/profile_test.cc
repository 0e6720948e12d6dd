// Tests of core/profile (the sensor profiles ingest and fit read).
#include "core/profile.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "ingest/test_util.h"

namespace chambercal {
namespace {

std::string ProfilesDir() { return std::string(CHAMBERCAL_SOURCE_DIR) + "/datasets/profiles"; }

TEST(Profile, ShippedProfilesLoad) {
  const auto names = ListProfiles(ProfilesDir());
  EXPECT_EQ(names, (std::vector<std::string>{"adxl345_itg3200", "bmi088", "icm42688p", "mpu6050",
                                             "xsens_mti"}));
  for (const auto& n : names) {
    const SensorProfile p = LoadProfile(n, ProfilesDir());
    EXPECT_EQ(p.name, n);
    for (Sensor s : kSensors) {
      const SensorChannelProfile& c = p.Channel(s);
      EXPECT_GT(c.sensitivity.minCoeff(), 0) << n;
      EXPECT_GT(c.full_scale_si, 0) << n;
      EXPECT_GT(c.noise_density_si, 0) << n;
      // The output code range holds the full scale.
      EXPECT_GE((c.counts_max - c.zero_counts.maxCoeff()) / c.sensitivity.maxCoeff(),
                0.99 * c.full_scale_si)
          << n << " " << SensorName(s);
    }
  }
}

TEST(Profile, NominalValuesAndConversions) {
  const SensorProfile a = LoadProfile("adxl345_itg3200", ProfilesDir());
  // 256 LSB/g in full resolution; 14.375 LSB/(deg/s).
  EXPECT_NEAR(a.sensor[0].sensitivity[0], 256 / 9.80665, 1e-5);
  EXPECT_NEAR(a.sensor[1].sensitivity[2], 14.375 * 180 / M_PI, 1e-5);
  EXPECT_EQ(a.sensor[0].counts_min, -4096);  // 13-bit signed
  EXPECT_EQ(a.sensor[0].counts_max, 4095);
  ASSERT_TRUE(a.temperature.available);
  EXPECT_DOUBLE_EQ(a.temperature.ToCelsius(-13200), 35);
  EXPECT_DOUBLE_EQ(a.temperature.ToCelsius(-13200 + 280), 36);
  const SensorParams nominal = a.sensor[1].Nominal();
  EXPECT_EQ(nominal.k, a.sensor[1].sensitivity);
  EXPECT_EQ(nominal.b, Eigen::Vector3d::Zero());
  const SensorProfile x = LoadProfile("xsens_mti", ProfilesDir());
  EXPECT_EQ(x.sensor[0].encoding, "offset_binary");
  EXPECT_EQ(x.sensor[0].zero_counts, Eigen::Vector3d::Constant(32768));
  EXPECT_EQ(x.sensor[0].counts_min, 0);
  EXPECT_EQ(x.sensor[0].counts_max, 65535);
  EXPECT_FALSE(x.temperature.available);
  const SensorProfile m = LoadProfile("mpu6050", ProfilesDir());
  EXPECT_NEAR(m.temperature.ToCelsius(0), 36.53, 1e-12);
}

TEST(Profile, LoadsByPathAndRejectsBadFiles) {
  ingest::testing::TempDir dir;
  const std::string good = R"({"format": "chambercal/profile/1",
    "accel": {"sensitivity_counts_per_si": [1, 2, 3], "full_scale_si": 20, "bits": 12},
    "gyro": {"sensitivity_counts_per_si": 5, "full_scale_si": 4, "encoding": "offset_binary"}})";
  ingest::testing::WriteText(dir.File("mine.json"), good);
  const SensorProfile p = LoadProfile(dir.File("mine.json"), "");
  EXPECT_EQ(p.name, "mine");
  EXPECT_EQ(p.sensor[0].sensitivity, Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(p.sensor[0].counts_max, 2047);
  EXPECT_EQ(p.sensor[1].zero_counts, Eigen::Vector3d::Constant(32768));
  EXPECT_FALSE(p.temperature.available);
  auto expect_bad = [&](const std::string& text, const std::string& what) {
    ingest::testing::WriteText(dir.File("bad.json"), text);
    const std::string e = ingest::testing::ExpectError(
        [&] { LoadProfile(dir.File("bad.json"), ""); }, ErrorKind::kInput, {what});
    EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
    EXPECT_EQ(e.find("WRONG"), std::string::npos) << e;
  };
  expect_bad("{", "not valid JSON");
  expect_bad(R"({"format": "chambercal/plateaus/1"})", "not a sensor profile");
  expect_bad(R"({"format": "chambercal/profile/1", "accel": {"full_scale_si": 1}, "gyro": {}})",
             "'accel.sensitivity_counts_per_si' is missing");
  std::string enc = good;
  enc.replace(enc.find("offset_binary"), 13, "gray");
  expect_bad(enc, "must be \"signed\" or \"offset_binary\"");
  const std::string e =
      ingest::testing::ExpectError([&] { LoadProfile("nope", ProfilesDir()); }, ErrorKind::kInput,
                                   {"unknown sensor profile 'nope'", "xsens_mti"});
  EXPECT_EQ(e.find("MISSING"), std::string::npos) << e;
}

TEST(Profile, DefaultFolderFindsTheSourceTree) {
  // Built from the repository: the source tree's datasets/profiles (unless
  // overridden by the environment).
  if (std::getenv("CHAMBERCAL_PROFILES_DIR") != nullptr) GTEST_SKIP();
  EXPECT_FALSE(DefaultProfilesDir().empty());
  EXPECT_FALSE(ListProfiles(DefaultProfilesDir()).empty());
}

}  // namespace
}  // namespace chambercal
