#include "report/limits.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "report/testing/synthetic.h"

namespace chambercal::report {
namespace {

const Check* Find(const std::vector<Check>& checks, const std::string& sensor,
                  const std::string& name_prefix) {
  for (const Check& c : checks) {
    if (c.sensor == sensor && c.name.rfind(name_prefix, 0) == 0) return &c;
  }
  return nullptr;
}

TEST(SensorClass, RecognisesTheShippedProfiles) {
  bool rec = false;
  EXPECT_EQ(SensorClassOf("mpu6050", &rec), "consumer");
  EXPECT_TRUE(rec);
  EXPECT_EQ(SensorClassOf("adxl345_itg3200"), "consumer");
  EXPECT_EQ(SensorClassOf("bmi088"), "industrial");
  EXPECT_EQ(SensorClassOf("ICM-42688-P"), "industrial");
  EXPECT_EQ(SensorClassOf("xsens_mti"), "tactical");
  EXPECT_EQ(SensorClassOf("my-custom-board", &rec), "consumer");
  EXPECT_FALSE(rec);
}

TEST(DefaultLimits, ProfileRefinesTheClassDefaults) {
  SensorProfile p;
  p.name = "mpu6050";
  p.sensor[0].sensitivity = Eigen::Vector3d::Constant(16384 / kStandardGravity);
  p.sensor[0].sensitivity_tolerance = 0.03;
  p.sensor[0].zero_offset_si = 0.7845;  // 80 mg
  p.sensor[0].noise_density_si = 400e-6 * kStandardGravity;
  p.sensor[1].sensitivity = Eigen::Vector3d::Constant(131 * 180 / M_PI);
  p.sensor[1].sensitivity_tolerance = 0.03;
  p.sensor[1].zero_offset_si = 20 * M_PI / 180;
  p.sensor[1].nonlinearity_pct = 0.2;
  const Limits l = DefaultLimits("mpu6050", &p);
  EXPECT_EQ(l.sensor[0].nonlinearity_max_pct, 0.5);  // not stated: the class default
  EXPECT_EQ(l.sensor[1].nonlinearity_max_pct, 0.2);
  EXPECT_NEAR(l.sensor[0].bias_max, 80, 0.01);
  EXPECT_NEAR(l.sensor[0].sensitivity_nominal, 16384, 1e-9);
  EXPECT_NEAR(l.sensor[0].sensitivity_tolerance_pct, 3, 1e-12);
  EXPECT_NEAR(l.sensor[0].noise_density_max, 600, 1e-9);  // 1.5 x 400 µg/√Hz
  EXPECT_NEAR(l.sensor[1].bias_max, 20, 1e-9);
  EXPECT_NEAR(l.sensor[1].sensitivity_nominal, 131, 1e-9);
  EXPECT_DOUBLE_EQ(l.sensor[1].bias_tempco_max,
                   DefaultLimitsForClass("consumer").sensor[1].bias_tempco_max);
}

TEST(ParseLimits, ReadsEveryKeyAndInheritsFromTheBaseClass) {
  const Limits l = ParseLimits(R"({
    "format": "chambercal/limits/1", "name": "incoming", "base_class": "industrial",
    "require_converged": false,
    "accel": {"bias_max_mg": 12.5, "sensitivity_nominal_lsb_per_g": 2048,
              "sensitivity_tolerance_pct": 2, "noise_density_max_ug_per_rthz": null},
    "gyro": {"bias_instability_max_dph": 8}
  })",
                               "limits.json");
  EXPECT_EQ(l.name, "incoming");
  EXPECT_FALSE(l.require_converged);
  EXPECT_DOUBLE_EQ(l.sensor[0].bias_max, 12.5);
  EXPECT_DOUBLE_EQ(l.sensor[0].sensitivity_nominal, 2048);
  EXPECT_TRUE(std::isnan(l.sensor[0].noise_density_max));  // removed by null
  EXPECT_DOUBLE_EQ(l.sensor[0].misalignment_max_mrad,
                   DefaultLimitsForClass("industrial").sensor[0].misalignment_max_mrad);
  EXPECT_DOUBLE_EQ(l.sensor[1].bias_instability_max, 8);
  EXPECT_EQ(l.source, "limits.json");
}

TEST(ParseLimits, WithoutBaseClassOnlyTheGivenLimitsApply) {
  const Limits l =
      ParseLimits(R"({"format": "chambercal/limits/1", "gyro": {"bias_max_dps": 3}})", "l.json");
  EXPECT_DOUBLE_EQ(l.sensor[1].bias_max, 3);
  EXPECT_TRUE(std::isnan(l.sensor[0].bias_max));
  EXPECT_TRUE(std::isnan(l.sensor[1].misalignment_max_mrad));
}

TEST(ParseLimits, RejectsMistakesWithTheFileName) {
  const char* bad[] = {
      "not json",
      R"({"accel": {}})",                                                    // no format
      R"({"format": "chambercal/limits/2"})",                                // wrong version
      R"({"format": "chambercal/limits/1", "acel": {}})",                    // unknown key
      R"({"format": "chambercal/limits/1", "accel": {"bias_max_dps": 1}})",  // gyro key in accel
      R"({"format": "chambercal/limits/1", "accel": {"bias_max_mg": -1}})",
      R"({"format": "chambercal/limits/1", "accel": {"bias_max_mg": "80"}})",
      R"({"format": "chambercal/limits/1", "base_class": "military"})",
      R"({"format": "chambercal/limits/1", "accel": {"sensitivity_tolerance_pct": 3}})",
  };
  for (const char* text : bad) {
    try {
      ParseLimits(text, "bad_limits.json");
      ADD_FAILURE() << "accepted: " << text;
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::kInput) << text;
      EXPECT_EQ(e.where().file, "bad_limits.json");
    }
  }
}

TEST(EvaluateLimits, GoodSyntheticUnitPassesConsumerDefaults) {
  const auto u = testing::MakeSyntheticUnit();
  const UnitQuantities q = ComputeQuantities(u.model, &u.fit, &u.plateaus);
  const auto checks = EvaluateLimits(DefaultLimitsForClass("consumer"), q);
  for (const Check& c : checks) {
    EXPECT_NE(c.status, CheckStatus::kFail) << c.sensor << " " << c.name << " " << c.measured;
  }
  EXPECT_TRUE(Passed(checks));
  // The bias check reports the synthetic unit's worst axis: z, 48 mg at T_ref.
  const Check* bias = Find(checks, "accel", "bias at");
  ASSERT_NE(bias, nullptr);
  EXPECT_EQ(bias->detail, "worst: z");
  EXPECT_EQ(bias->measured, "48 mg");
}

TEST(EvaluateLimits, LargeBiasAndDivergedPlateauFail) {
  testing::SyntheticOptions o;
  o.accel_bias_scale = 3;  // x bias 35 mg -> 105 mg, above the 80 mg limit
  o.not_converged_plateau = 2;
  const auto u = testing::MakeSyntheticUnit(o);
  const UnitQuantities q = ComputeQuantities(u.model, &u.fit, &u.plateaus);
  const auto checks = EvaluateLimits(DefaultLimitsForClass("consumer"), q);
  EXPECT_FALSE(Passed(checks));
  const Check* bias = Find(checks, "accel", "bias at");
  ASSERT_NE(bias, nullptr);
  EXPECT_EQ(bias->status, CheckStatus::kFail);
  EXPECT_EQ(bias->detail, "worst: x");
  const Check* conv = Find(checks, "gyro", "plateau fits converged");
  ASSERT_NE(conv, nullptr);
  EXPECT_EQ(conv->status, CheckStatus::kFail);
  EXPECT_EQ(conv->measured, "8 of 9");
  EXPECT_EQ(conv->detail, "not converged: plateau 2");
}

// The consistency check appears only when fit.json carries the gate's
// result, and fails the unit as a data / model problem when a plateau fit
// is inconsistent, although every limit passes.
TEST(EvaluateLimits, InconsistentPlateauFailsTheConsistencyCheck) {
  auto u = testing::MakeSyntheticUnit();
  {
    const UnitQuantities q = ComputeQuantities(u.model, &u.fit, &u.plateaus);
    const auto checks = EvaluateLimits(DefaultLimitsForClass("consumer"), q);
    // No plateau ran the gate: the check says so and does not pass or fail.
    const Check* c = Find(checks, "accel", "data / model consistency");
    ASSERT_NE(c, nullptr);
    EXPECT_EQ(c->status, CheckStatus::kNotEvaluated);
    EXPECT_EQ(c->measured, "not checked");
  }
  for (PlateauFit& pf : u.fit.plateaus) {
    for (SensorFit& f : pf.sensor) {
      f.chi2 = f.dof;
      f.p_value = 0.5;
    }
  }
  SensorFit& bad = u.fit.plateaus[1].sensor[0];
  bad.status = kStatusInconsistent;
  bad.chi2 = 40 * bad.dof;
  bad.p_value = 1e-30;
  bad.worst_poses = {{8, true, 900, 1e-190}};
  const UnitQuantities q = ComputeQuantities(u.model, &u.fit, &u.plateaus);
  const auto checks = EvaluateLimits(DefaultLimitsForClass("consumer"), q);
  EXPECT_FALSE(Passed(checks));
  const Check* accel = Find(checks, "accel", "data / model consistency");
  ASSERT_NE(accel, nullptr);
  EXPECT_EQ(accel->kind, CheckKind::kConsistency);
  EXPECT_EQ(accel->status, CheckStatus::kFail);
  EXPECT_NE(accel->detail.find("plateau " + std::to_string(u.fit.plateaus[1].plateau)),
            std::string::npos)
      << accel->detail;
  EXPECT_NE(accel->detail.find("8 (train) 900"), std::string::npos) << accel->detail;
  const Check* gyro = Find(checks, "gyro", "data / model consistency");
  ASSERT_NE(gyro, nullptr);
  EXPECT_EQ(gyro->status, CheckStatus::kPass);
  for (const Check& c : checks) {
    if (c.kind == CheckKind::kLimit) EXPECT_NE(c.status, CheckStatus::kFail) << c.name;
  }
}

// The nonlinearity row: absent without a check in the fit; PASS when
// below the limit or not significant; FAIL only significant and above it.
TEST(EvaluateLimits, NonlinearityFailsOnlyWhenSignificantAndAboveTheLimit) {
  auto u = testing::MakeSyntheticUnit();
  static constexpr char kName[] = "nonlinearity";
  {
    const UnitQuantities q = ComputeQuantities(u.model, &u.fit, &u.plateaus);
    EXPECT_EQ(Find(EvaluateLimits(DefaultLimitsForClass("consumer"), q), "accel", kName), nullptr);
  }
  auto with = [&u](double pct, bool significant) {
    NonlinearityFit n;
    n.p_threshold = 1e-6;
    n.axis[1].pct = pct;
    n.axis[1].pct_std = 0.01;
    n.axis[1].z = pct / 0.01;
    n.axis[1].significant = significant;
    for (PlateauFit& pf : u.fit.plateaus) pf.sensor[0].nonlinearity = NonlinearityFit{};
    u.fit.plateaus[1].sensor[0].nonlinearity = n;
    const UnitQuantities q = ComputeQuantities(u.model, &u.fit, &u.plateaus);
    const auto checks = EvaluateLimits(DefaultLimitsForClass("consumer"), q);
    EXPECT_EQ(Find(checks, "gyro", kName), nullptr);
    const Check* c = Find(checks, "accel", kName);
    return c ? *c : Check{};
  };
  EXPECT_EQ(with(0.2, true).status, CheckStatus::kPass);
  EXPECT_EQ(with(-0.7, false).status, CheckStatus::kPass);
  const Check fail = with(-0.7, true);
  EXPECT_EQ(fail.status, CheckStatus::kFail);
  EXPECT_EQ(fail.limit, "≤ 0.5 % when significant");
  EXPECT_NE(fail.detail.find("worst: y, plateau " + std::to_string(u.fit.plateaus[1].plateau)),
            std::string::npos)
      << fail.detail;
  EXPECT_NE(fail.measured.find("-0.7"), std::string::npos) << fail.measured;
}

// The g-sensitivity row: absent without K_g in the model; with it, the
// largest entry at T_ref referred to the input in (deg/s)/g, informational
// (no profile states a limit), so the unit still passes.
TEST(EvaluateLimits, GSensitivityRowIsInformational) {
  auto u = testing::MakeSyntheticUnit();
  static constexpr char kName[] = "g-sensitivity";
  {
    const UnitQuantities q = ComputeQuantities(u.model, &u.fit, &u.plateaus);
    EXPECT_EQ(Find(EvaluateLimits(DefaultLimitsForClass("consumer"), q), "gyro", kName), nullptr);
  }
  const double to_si = 3.14159265358979323846 / 180 / kStandardGravity;
  const Eigen::Matrix3d k_in = Eigen::Vector3d(0.1, -0.1, 0.12).asDiagonal() * to_si;
  const Eigen::Matrix3d k_out = u.model.Evaluate(Sensor::kGyro, u.model.t_ref_c).M() * k_in;
  std::array<ParamPolynomial, kNumGSensitivity> g;
  for (int i = 0; i < kNumGSensitivity; ++i) {
    g[i].coeffs = {k_out(i / 3, i % 3)};
    g[i].covariance = Eigen::MatrixXd::Constant(1, 1, 1e-6);
  }
  u.model.g_sensitivity = g;
  const UnitQuantities q = ComputeQuantities(u.model, &u.fit, &u.plateaus);
  EXPECT_NEAR(q.sensor[1].g_sensitivity_max.value, 0.12, 1e-9);
  EXPECT_EQ(q.sensor[1].g_sensitivity_entry, "g_zz");
  const auto checks = EvaluateLimits(DefaultLimitsForClass("consumer"), q);
  const Check* c = Find(checks, "gyro", kName);
  ASSERT_NE(c, nullptr);
  EXPECT_EQ(c->status, CheckStatus::kNotEvaluated);
  EXPECT_NE(c->measured.find("0.12 ±"), std::string::npos) << c->measured;
  EXPECT_NE(c->detail.find("g_zz"), std::string::npos) << c->detail;
  EXPECT_TRUE(Passed(checks));
}

TEST(EvaluateLimits, MissingQuantitiesAreNotEvaluatedAndDoNotFail) {
  testing::SyntheticOptions o;
  o.with_noise = false;
  const auto u = testing::MakeSyntheticUnit(o);
  const UnitQuantities q = ComputeQuantities(u.model, nullptr, nullptr);  // model only
  Limits l = DefaultLimitsForClass("tactical");
  const auto checks = EvaluateLimits(l, q);
  const Check* noise = Find(checks, "accel", "noise density");
  ASSERT_NE(noise, nullptr);
  EXPECT_EQ(noise->status, CheckStatus::kNotEvaluated);
  const Check* conv = Find(checks, "accel", "plateau fits converged");
  ASSERT_NE(conv, nullptr);
  EXPECT_EQ(conv->status, CheckStatus::kNotEvaluated);
}

TEST(Quantities, UnitConversions) {
  const auto u = testing::MakeSyntheticUnit();
  QuantityOptions qo;
  const UnitQuantities q = ComputeQuantities(u.model, &u.fit, &u.plateaus, qo);
  // The synthetic accelerometer x axis: 16384 LSB/g x 1.004, bias 35 mg,
  // +120 ppm/°C; gyro x: 131 LSB/(°/s) x 0.995, bias 1.6 °/s.
  EXPECT_NEAR(q.sensor[0].sensitivity[0].value, 16384 * 1.004, 1e-6);
  EXPECT_NEAR(q.sensor[0].bias[0].value, 35, 1e-9);
  EXPECT_NEAR(q.sensor[0].sensitivity_slope_ppm[0].value, 120, 1e-9);
  EXPECT_NEAR(q.sensor[0].bias_slope[0].value, 0.30, 1e-12);
  EXPECT_NEAR(q.sensor[1].sensitivity[0].value, 131 * 0.995, 1e-9);
  EXPECT_NEAR(q.sensor[1].bias[0].value, 1.6, 1e-12);
  EXPECT_NEAR(q.sensor[0].alpha_mrad[0].value, 4.1, 1e-12);
  EXPECT_EQ(q.sensor[0].sensitivity_unit, "LSB/g");
  EXPECT_EQ(q.sensor[1].sensitivity_unit, "LSB/(°/s)");
  // Noise: the white-noise density [counts/√Hz] divided by the model's k at
  // the plateau's temperature; VRW = density [(m/s²)/√Hz] x 60, ARW the same
  // in °; bias instability in µg and °/h.
  ASSERT_FALSE(q.sensor[0].noise.empty());
  const Plateau& p0 = u.plateaus.plateaus[0];
  const double ka = u.model.Evaluate(Sensor::kAccel, p0.temp_c).k[0];
  const double kg = u.model.Evaluate(Sensor::kGyro, p0.temp_c).k[0];
  const AllanCurve& ca = p0.noise->sensor[0];
  const AllanCurve& cg = p0.noise->sensor[1];
  const double rel = 1e-12;  // pure arithmetic
  EXPECT_NEAR(q.sensor[0].noise[0].density[0],
              ca.white_noise_density[0] / ka / kStandardGravity * 1e6, rel * 400);
  EXPECT_NEAR(q.sensor[0].noise[0].random_walk[0], ca.white_noise_density[0] / ka * 60, rel);
  EXPECT_NEAR(q.sensor[1].noise[0].density[0], cg.white_noise_density[0] / kg * 180 / M_PI, rel);
  EXPECT_NEAR(q.sensor[1].noise[0].random_walk[0], cg.white_noise_density[0] / kg * 180 / M_PI * 60,
              rel);
  EXPECT_NEAR(q.sensor[1].noise[0].bias_instability[0],
              cg.bias_instability[0] / kg * 180 / M_PI * 3600, rel * 30);
  // Against the synthetic unit's nominal values (defined with k at T_ref;
  // k at -40 °C differs by < 1 %).
  EXPECT_NEAR(q.sensor[0].noise[0].density[0], 380, 0.01 * 380);
  EXPECT_NEAR(q.sensor[1].noise[0].bias_instability[0], 25, 0.02 * 25);
}

TEST(Quantities, CompensationErrorIsZeroWhenTheModelMatchesTheFit) {
  auto u = testing::MakeSyntheticUnit();
  // Replace every plateau fit by the model at its temperature: the thermal
  // compensation then reproduces the fit exactly.
  for (PlateauFit& p : u.fit.plateaus) {
    for (Sensor s : kSensors) {
      p.sensor[static_cast<int>(s)].params = u.model.Evaluate(s, p.temp_c).ToVector();
    }
  }
  const UnitQuantities q = ComputeQuantities(u.model, &u.fit, &u.plateaus);
  // Round-off of Predict/Correct on counts of order 1e4: far below 1e-9 mg.
  EXPECT_LT(q.sensor[0].error_compensated_worst, 1e-9);
  EXPECT_LT(q.sensor[1].error_compensated_worst, 1e-9);
  // Frozen at 25 °C, the -40 °C plateau is off by the drift: the synthetic z
  // bias drifts 0.45 mg/°C (+0.002 mg/°C²), i.e. about 21 mg over 65 °C alone.
  EXPECT_GT(q.sensor[0].error_fixed_worst, 20);
}

TEST(Quantities, ZeroCountsAreSubtractedFromBiases) {
  auto u = testing::MakeSyntheticUnit();
  const double offset = 32768;
  for (int a = 0; a < 3; ++a) u.model.params[0][kBx + a].coeffs[0] += offset;
  QuantityOptions qo;
  qo.zero_counts[0] = Eigen::Vector3d::Constant(offset);
  const UnitQuantities q = ComputeQuantities(u.model, nullptr, nullptr, qo);
  EXPECT_NEAR(q.sensor[0].bias[0].value, 35, 1e-9);
}

}  // namespace
}  // namespace chambercal::report
