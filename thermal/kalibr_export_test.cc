// Kalibr export on synthetic plateaus whose Allan curves are exact: the
// white-noise line N / sqrt(tau) and the random-walk line K sqrt(tau / 3)
// (IEEE Std 952 annex C). No randomness: the tolerances follow from the
// curves' algebra (stated at each check).
#include "thermal/kalibr_export.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "core/error.h"

namespace chambercal {
namespace {

// 8 points per decade from 0.01 s to tau_max.
std::vector<double> Taus(double tau_max) {
  std::vector<double> t;
  for (int i = 0; 0.01 * std::pow(10.0, i / 8.0) <= tau_max * (1 + 1e-12); ++i) {
    t.push_back(0.01 * std::pow(10.0, i / 8.0));
  }
  return t;
}

// ADEV of white noise N plus a bias random walk K.
AllanCurve Curve(const Eigen::Vector3d& n, const Eigen::Vector3d& k, double tau_max) {
  AllanCurve c;
  c.tau_s = Taus(tau_max);
  for (int ax = 0; ax < 3; ++ax) {
    for (double t : c.tau_s) {
      c.adev[ax].push_back(std::sqrt(n[ax] * n[ax] / t + k[ax] * k[ax] * t / 3));
    }
  }
  c.white_noise_density = n;  // what ingest fits on the -1/2 line
  return c;
}

Plateau NoisePlateau(int index, double temp_c, const std::array<AllanCurve, 2>& curves) {
  Plateau p;
  p.index = index;
  p.temp_c = temp_c;
  p.noise = NoiseStats{};
  p.noise->sensor = curves;
  return p;
}

// Scale k = k0 + 0.01 (T - 25) per axis, everything else zero.
ThermalModel ScaleModel(const Eigen::Vector3d& k_accel, const Eigen::Vector3d& k_gyro) {
  ThermalModel m;
  m.t_ref_c = 25;
  m.t_min_c = -10;
  m.t_max_c = 60;
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) m.params[s][i].coeffs = {0.0};
    for (int ax = 0; ax < 3; ++ax) {
      m.params[s][ax].order = 1;
      m.params[s][ax].coeffs = {(s == 0 ? k_accel : k_gyro)[ax], 0.01};
    }
  }
  return m;
}

const Eigen::Vector3d kAccelN{400, 500, 300}, kGyroN{8, 6, 7};     // counts/sqrt(Hz)
const Eigen::Vector3d kAccelK{20, 30, 25}, kGyroK{0.5, 0.4, 0.6};  // counts/sqrt(s)
const Eigen::Vector3d kAccelScale{26, 27, 25}, kGyroScale{820, 830, 800};

TEST(KalibrExport, WhiteNoiseDensityInSiAtThePlateauTemperature) {
  PlateausArtifact a;
  a.summary.rate_hz = 200;
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  a.plateaus.push_back(NoisePlateau(0, 5, {Curve(kAccelN, zero, 100), Curve(kGyroN, zero, 100)}));
  a.plateaus.push_back(NoisePlateau(1, 35, {Curve(kAccelN, zero, 100), Curve(kGyroN, zero, 100)}));
  const ThermalModel m = ScaleModel(kAccelScale, kGyroScale);
  const KalibrNoise k = ComputeKalibrNoise(a, m, KalibrOptions{});  // 25 degC: plateau 1
  EXPECT_EQ(k.plateau, 1);
  EXPECT_EQ(k.update_rate_hz, 200);
  const double t = 35 - 25;
  for (int ax = 0; ax < 3; ++ax) {
    // Exact up to rounding: N / k(35 degC).
    EXPECT_NEAR(k.sensor[0].noise_density[ax], kAccelN[ax] / (kAccelScale[ax] + 0.01 * t),
                1e-12 * k.sensor[0].noise_density[ax]);
    EXPECT_NEAR(k.sensor[1].noise_density[ax], kGyroN[ax] / (kGyroScale[ax] + 0.01 * t),
                1e-12 * k.sensor[1].noise_density[ax]);
    // Pure white noise: no +1/2 region; the bound min ADEV sqrt(3 / tau) is
    // at the last tau: N sqrt(3) / tau_max.
    EXPECT_FALSE(k.sensor[0].random_walk_measured[ax]);
    const double tau_max = Taus(100).back();
    EXPECT_NEAR(k.sensor[0].random_walk[ax],
                kAccelN[ax] * std::sqrt(3.0) / tau_max / (kAccelScale[ax] + 0.01 * t),
                1e-12 * k.sensor[0].random_walk[ax]);
  }
  const std::string text = FormatKalibr(k, "unit\n7", KalibrOptions{});
  // Kalibr takes the largest axis; "%.6e" has the point PyYAML needs.
  char want[64];
  std::snprintf(want, sizeof(want), "accelerometer_noise_density: %.6e",
                k.sensor[0].noise_density.maxCoeff());
  EXPECT_NE(text.find(want), std::string::npos) << text;
  EXPECT_NE(text.find("gyroscope_random_walk NOT MEASURED on axes x y z"), std::string::npos);
  EXPECT_NE(text.find("update_rate: 2.000000e+02"), std::string::npos);
  EXPECT_NE(text.find("rostopic: /imu0"), std::string::npos);
  EXPECT_NE(text.find("# unit unit 7,"), std::string::npos);  // on its comment line
}

TEST(KalibrExport, RandomWalkFittedOnThePlusHalfRegion) {
  PlateausArtifact a;
  a.summary.rate_hz = 100;
  a.plateaus.push_back(
      NoisePlateau(4, 20, {Curve(kAccelN, kAccelK, 1e5), Curve(kGyroN, kGyroK, 1e5)}));
  const ThermalModel m = ScaleModel(kAccelScale, kGyroScale);
  KalibrOptions o;
  o.temp_c = -40;
  const KalibrNoise k = ComputeKalibrNoise(a, m, o);
  const double t = 20 - 25;
  for (int s = 0; s < 2; ++s) {
    const Eigen::Vector3d& kk = s == 0 ? kAccelK : kGyroK;
    const Eigen::Vector3d& scale = s == 0 ? kAccelScale : kGyroScale;
    for (int ax = 0; ax < 3; ++ax) {
      ASSERT_TRUE(k.sensor[s].random_walk_measured[ax]);
      // Each point gives K sqrt(1 + r), r = 3 N^2 / (K^2 tau^2) (the white
      // part's share), and every point past the minimum has r < 1, so the
      // geometric mean lies in [K, sqrt(2) K].
      const double want = kk[ax] / (scale[ax] + 0.01 * t);
      EXPECT_GE(k.sensor[s].random_walk[ax], want * (1 - 1e-12));
      EXPECT_LE(k.sensor[s].random_walk[ax], want * std::sqrt(2.0));
    }
  }
  EXPECT_EQ(FormatKalibr(k, "u", o).find("NOT MEASURED"), std::string::npos);
}

TEST(KalibrExport, RefusesPlateausWithoutNoiseOrOtherUnits) {
  PlateausArtifact a;
  a.summary.rate_hz = 100;
  a.plateaus.emplace_back();  // no Allan analysis
  const ThermalModel m = ScaleModel(kAccelScale, kGyroScale);
  EXPECT_THROW(ComputeKalibrNoise(a, m, KalibrOptions{}), Error);
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  a.plateaus.push_back(NoisePlateau(1, 25, {Curve(kAccelN, zero, 10), Curve(kGyroN, zero, 10)}));
  EXPECT_EQ(ComputeKalibrNoise(a, m, KalibrOptions{}).plateau, 1);
  a.units[1] = "rad/s";
  try {
    ComputeKalibrNoise(a, m, KalibrOptions{});
    ADD_FAILURE() << "no error for different units";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
  }
}

}  // namespace
}  // namespace chambercal
