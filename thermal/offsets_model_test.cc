// The offsets-only model from noise-free plateaus of a still unit whose
// scales and misalignments drift with temperature (the base model is the
// truth): the fit takes the base's predicted change of the 1 g reading out of
// the accelerometer's drift, and the thermal stage carries the base's
// polynomials and covariance blocks.
#include "thermal/offsets_model.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "fit/offsets_fit.h"
#include "thermal/thermal_fit.h"

namespace chambercal {
namespace {

constexpr double kG = 9.80665;

// Every parameter linear in (T - 25): value c0 + c1 dT, coefficient
// covariance diag(v, v / 100), and a joint covariance with one cross term
// between k_x and alpha_zy.
ThermalModel LinearBase() {
  ThermalModel m;
  m.unit_id = "base";
  m.units = {"m/s^2", "rad/s"};
  m.t_ref_c = 25;
  m.t_min_c = -10;
  m.t_max_c = 60;
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      ParamPolynomial& p = m.params[s][i];
      p.order = 1;
      const double c0 = i < kBx ? 1.0 + 0.01 * i : i <= kBz ? 0.05 * (i - 4) : 1e-3 * (i - 7);
      const double c1 = i < kBx ? 2e-4 : i <= kBz ? 1e-3 * (s + 1) : 1e-5;
      p.coeffs = {c0, c1};
      p.covariance = Eigen::Vector2d(1e-8, 1e-10).asDiagonal();
    }
    m.coeff_covariance[s] = Eigen::MatrixXd::Zero(24, 24);
    for (int i = 0; i < kNumParams; ++i) {
      m.coeff_covariance[s].block(2 * i, 2 * i, 2, 2) = m.params[s][i].covariance;
    }
    m.coeff_covariance[s](2 * kKx, 2 * kAlphaZY) = m.coeff_covariance[s](2 * kAlphaZY, 2 * kKx) =
        5e-9;
  }
  return m;
}

// Noise-free plateaus of the unit at rest, tilted (gravity not along an
// axis), read through the base model.
PlateausArtifact StillPlateaus(const ThermalModel& truth) {
  PlateausArtifact a;
  a.unit_id = "u";
  a.units = truth.units;
  a.gravity_mps2 = kG;
  const Eigen::Vector3d f = kG * Eigen::Vector3d(0.1, -0.2, 1).normalized();
  for (int p = 0; p < 6; ++p) {
    Plateau pl;
    pl.index = p;
    pl.temp_c = pl.temp_min_c = pl.temp_max_c = 10.0 * p;
    PoseStats r;
    r.n_samples = 1000;
    r.temp_c = pl.temp_c;
    const SensorParams acc = truth.Evaluate(Sensor::kAccel, pl.temp_c);
    r.mean[0] = acc.Predict(f);
    r.mean[1] = truth.Evaluate(Sensor::kGyro, pl.temp_c).b;
    r.cov[0] = r.cov[1] = Eigen::Matrix3d::Identity() * 1e-4;
    pl.poses.push_back(r);
    a.plateaus.push_back(pl);
  }
  return a;
}

ThermalModel Regressed(const FitArtifact& fit) {
  ThermalOptions o;
  o.fixed_order = 1;
  return FitThermalModel(o, fit, nullptr);
}

TEST(OffsetsModel, BaseScalesCarriedAndDriftExact) {
  const ThermalModel base = LinearBase();
  OffsetsFitOptions fo;
  fo.base = &base;
  const FitArtifact fit = FitOffsets(fo, StillPlateaus(base), nullptr);
  ThermalModel m = Regressed(fit);
  std::vector<std::string> warnings;
  CompleteOffsetsModel(fit, &base, &m, &warnings);
  EXPECT_EQ(m.method, ModelMethod::kOffsets);
  EXPECT_TRUE(warnings.empty());
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      const bool offset = i >= kBx && i <= kBz;
      EXPECT_EQ((*m.scope)[s][i], offset ? (s == 0 ? ParamScope::kDrift : ParamScope::kCalibrated)
                                         : ParamScope::kBaseModel);
      if (!offset) EXPECT_EQ(m.params[s][i].coeffs, base.params[s][i].coeffs);
    }
    // Offsets: the truth's slope (gyroscope: value too), since the base's
    // K(T) and T(T) are taken out of the accelerometer's reading. Not exact
    // for the accelerometer: the specific force f is found through
    // M(Tbar)^-1 mean_p M(T_p), off from f by about |dM/dT|^2 var(T) (M is
    // quadratic in T): (2e-4)^2 x 290 x g = 1.1e-4 m/s^2, which the slope
    // of M (2e-4 per degC) turns into 2.3e-8 m/s^2 per degC at most.
    for (int a = 0; a < 3; ++a) {
      EXPECT_NEAR(m.params[s][kBx + a].coeffs[1], base.params[s][kBx + a].coeffs[1],
                  s == 0 ? 2.3e-8 : 1e-12);
      if (s == 1) {
        EXPECT_NEAR(m.params[s][kBx + a].coeffs[0], base.params[s][kBx + a].coeffs[0], 1e-12);
      }
    }
    // Covariance: the base's blocks (with its cross term), the regression's
    // offset blocks, nothing between the two.
    const Eigen::MatrixXd& c = m.coeff_covariance[s];
    ASSERT_EQ(c.rows(), m.NumCoeffs(static_cast<Sensor>(s)));
    const int kx = m.CoeffIndex(static_cast<Sensor>(s), kKx, 0);
    const int azy = m.CoeffIndex(static_cast<Sensor>(s), kAlphaZY, 0);
    const int bx = m.CoeffIndex(static_cast<Sensor>(s), kBx, 0);
    EXPECT_EQ(c(kx, azy), 5e-9);
    EXPECT_EQ(c(kx + 1, kx + 1), 1e-10);
    EXPECT_EQ(c(bx, kx), 0);
    // (The regression's joint block equals its per-parameter one up to
    // rounding: they are computed along different paths.)
    EXPECT_TRUE(c.block(bx, bx, 2, 2).isApprox(m.params[s][kBx].covariance, 1e-9));
    EXPECT_GT(c(bx, bx), 0);
  }
}

TEST(OffsetsModel, NominalScalesHeldAndMarked) {
  OffsetsFitOptions fo;
  SensorParams unit;  // k = 1, b = 0, alpha = 0
  fo.nominal = {unit, unit};
  const FitArtifact fit = FitOffsets(fo, StillPlateaus(LinearBase()), nullptr);
  ThermalModel m = Regressed(fit);
  std::vector<std::string> warnings;
  CompleteOffsetsModel(fit, nullptr, &m, &warnings);
  for (int s = 0; s < 2; ++s) {
    EXPECT_EQ((*m.scope)[s][kKy], ParamScope::kNominal);
    EXPECT_EQ(m.params[s][kKy].coeffs, std::vector<double>{1.0});
    EXPECT_EQ(m.params[s][kAlphaXZ].coeffs, std::vector<double>{0.0});
  }
}

TEST(OffsetsModel, MismatchedBaseIsAUsageError) {
  const ThermalModel base = LinearBase();
  OffsetsFitOptions fo;
  fo.base = &base;
  const FitArtifact fit = FitOffsets(fo, StillPlateaus(base), nullptr);
  std::vector<std::string> warnings;
  ThermalModel m = Regressed(fit);
  try {
    CompleteOffsetsModel(fit, nullptr, &m, &warnings);
    FAIL() << "no base model accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kUsage);
  }
  ThermalModel other = base;
  other.t_ref_c = 30;
  m = Regressed(fit);
  EXPECT_THROW(CompleteOffsetsModel(fit, &other, &m, &warnings), Error);
  EXPECT_FALSE(IsOffsetsFit(FitArtifact{}));
  EXPECT_TRUE(IsOffsetsFit(fit));
}

TEST(OffsetsModel, AnotherOrientationIsRefused) {
  const ThermalModel base = LinearBase();
  PlateausArtifact p = StillPlateaus(base);
  p.plateaus[3].poses[0].mean[0] =
      base.Evaluate(Sensor::kAccel, 30).Predict(kG * Eigen::Vector3d::UnitX());
  OffsetsFitOptions fo;
  fo.base = &base;
  EXPECT_THROW(FitOffsets(fo, p, nullptr), Error);
}

}  // namespace
}  // namespace chambercal
