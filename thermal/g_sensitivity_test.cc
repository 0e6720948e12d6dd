// The gyroscope g-sensitivity in the thermal stage: its regression on
// temperature, and what the exports do with it.
#include "thermal/g_sensitivity_model.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "tests/temp_dir.h"
#include "thermal/compensator.h"
#include "thermal/export.h"

namespace chambercal {
namespace {

constexpr double kDegPerRad = 180.0 / 3.14159265358979323846;
// The ITG-3200 driver scale, 14.375 LSB/(deg/s), in counts per rad/s.
constexpr double kGyroCounts = 14.375 * kDegPerRad;

// Plateau fits at `temps` whose gyro K_g is exactly k0 + k1 (T - 25) with a
// sigma of 1e-3 per entry.
std::vector<PlateauFit> Plateaus(const std::vector<double>& temps, const Eigen::Matrix3d& k0,
                                 const Eigen::Matrix3d& k1) {
  std::vector<PlateauFit> out;
  for (double t : temps) {
    PlateauFit p;
    p.temp_c = t;
    GSensitivityFit& g = p.sensor[static_cast<int>(Sensor::kGyro)].g_sensitivity;
    g.use = GSensitivityUse::kEstimated;
    g.k_g = k0 + (t - 25) * k1;
    g.covariance = 1e-6 * GSensitivityMatrix::Identity();
    out.push_back(p);
  }
  return out;
}

std::vector<const PlateauFit*> Pointers(const std::vector<PlateauFit>& v) {
  std::vector<const PlateauFit*> out;
  for (const PlateauFit& p : v) out.push_back(&p);
  return out;
}

// Exact data, linear in temperature on the diagonal and constant off it:
// AIC (chi2 + 2 (order + 1)) selects order 1 and 0 (chi2 = 0 there, far
// above 0 for a constant on the diagonal), and the polynomials reproduce
// K_g at any temperature.
TEST(GSensitivityModel, RegressesEachEntryOnTemperature) {
  Eigen::Matrix3d k0 = Eigen::Matrix3d::Constant(0.03);
  k0.diagonal().setConstant(0.15);
  const Eigen::Matrix3d k1 = Eigen::Matrix3d::Identity() * 2e-4;
  const auto fits = Plateaus({-20, 0, 20, 40, 60}, k0, k1);
  const auto g = RegressGSensitivity(ThermalOptions{}, Pointers(fits));
  ASSERT_TRUE(g.has_value());
  EXPECT_EQ(g->plateaus, 5);
  ThermalModel m;
  m.t_ref_c = 25;
  m.g_sensitivity = g->polys;
  for (double t : {-20.0, 10.0, 60.0}) {
    EXPECT_LT((m.GSensitivityAt(t) - (k0 + (t - 25) * k1)).cwiseAbs().maxCoeff(), 1e-12) << t;
  }
  EXPECT_EQ(g->polys[0].order, 1);  // g_xx drifts
  EXPECT_EQ(g->polys[1].order, 0);  // g_xy does not
  EXPECT_EQ(g->polys[1].covariance.rows(), g->polys[1].order + 1);
  // A constant model (fixed order 0): the weighted mean.
  ThermalOptions constant;
  constant.fixed_order = 0;
  const auto c = RegressGSensitivity(constant, Pointers(fits));
  ASSERT_TRUE(c.has_value());
  EXPECT_EQ(c->polys[0].order, 0);
  EXPECT_NEAR(c->polys[0].coeffs[0], k0(0, 0) + 2e-4 * (20 - 25), 1e-12);
  // No plateau estimated it: no model.
  std::vector<PlateauFit> none = fits;
  for (PlateauFit& p : none) p.sensor[1].g_sensitivity.use = GSensitivityUse::kNotDetermined;
  EXPECT_FALSE(RegressGSensitivity(ThermalOptions{}, Pointers(none)).has_value());
}

// A constant model with the driver's scale, no offset or misalignment, and
// K_g = diag(c) counts per m/s^2, valid -40..85 degC.
ThermalModel GSensitiveModel(double c) {
  ThermalModel m;
  m.unit_id = "kg";
  m.t_ref_c = 25;
  m.t_min_c = -40;
  m.t_max_c = 85;
  const std::array<double, 2> k = {256.0 / kStandardGravity, kGyroCounts};
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < kNumParams; ++i) {
      ParamPolynomial& p = m.params[s][i];
      p.coeffs = {i < 3 ? k[s] : 0.0};
      p.covariance = Eigen::MatrixXd::Zero(1, 1);
    }
  }
  std::array<ParamPolynomial, kNumGSensitivity> g;
  for (int i = 0; i < kNumGSensitivity; ++i) {
    g[i].order = 1;
    g[i].coeffs = {i % 4 == 0 ? c : 0.0, i == 5 ? 1e-3 * c : 0.0};
    g[i].covariance = Eigen::Matrix2d::Zero();
  }
  m.g_sensitivity = g;
  return m;
}

// PX4 and ArduPilot cannot carry K_g: the gyro residuals they print include
// it. At +-g on an axis the uncorrected K_g g is c g / k rad/s on that axis
// (g_yz's drift, at most 0.06 c, adds less on y at +-g along z); the offset
// polynomial itself is exact, so all three figures are c g / k.
TEST(GSensitivityExport, FirmwareResidualIncludesIt) {
  const double c = 0.1 * 14.375 / kStandardGravity;  // 0.1 (deg/s)/g
  const ThermalModel m = GSensitiveModel(c);
  for (ExportFormat f : {ExportFormat::kPx4, ExportFormat::kArduPilot}) {
    ExportOptions o;
    o.format = f;
    o.counts_per_si = {256.0 / kStandardGravity, kGyroCounts};
    ExportSummary s;
    FormatExport(m, o, &s);
    const double want = c * kStandardGravity / kGyroCounts;  // rad/s
    const ExportResidual& g = s.residual[static_cast<int>(Sensor::kGyro)];
    EXPECT_NEAR(g.offset_si[0], want, 1e-6 * want) << ExportFormatName(f);
    EXPECT_NEAR(g.drift_si[0], want, 1e-6 * want) << ExportFormatName(f);
    EXPECT_NEAR(g.firmware_si[0], want, 1e-6 * want) << ExportFormatName(f);
    EXPECT_NEAR(g.drift_si[1], want, 1e-6 * want) << ExportFormatName(f);
    bool warned = false;
    for (const std::string& w : s.warnings) warned |= w.find("g-sensitivity") != std::string::npos;
    EXPECT_TRUE(warned) << ExportFormatName(f);
    // The accelerometer is unaffected.
    EXPECT_LT(s.residual[0].drift_si.maxCoeff(), 1e-12);
  }
}

// The JSON export carries every K_g coefficient; the C header compiles as
// C99 and its remove-then-correct gives Compensator::ApplyGyro.
TEST(GSensitivityExport, JsonAndHeaderCarryIt) {
  const ThermalModel m = GSensitiveModel(0.2);
  ExportOptions o;
  o.format = ExportFormat::kJson;
  const auto j = nlohmann::json::parse(FormatExport(m, o, nullptr));
  for (int i = 0; i < kNumGSensitivity; ++i) {
    EXPECT_EQ(j.at("g_sensitivity").at(GSensitivityNames()[i]).get<std::vector<double>>(),
              (*m.g_sensitivity)[i].coeffs);
  }
  if (std::system("command -v cc > /dev/null 2>&1") != 0) GTEST_SKIP() << "no C compiler";
  o.format = ExportFormat::kHeader;
  o.c_prefix = "kg";
  const testing::TempDir tmp;
  const std::filesystem::path dir = tmp.path();
  std::ofstream(dir / "model.h") << FormatExport(m, o, nullptr);
  std::ofstream(dir / "main.c") << R"(#include <stdio.h>
#include "model.h"
int main(void) {
  const double raw[3] = {12.0, -250.0, 30.0}, f[3] = {1.5, -9.0, 3.0};
  const double temps[3] = {-60.0, 33.0, 95.0};
  int t;
  for (t = 0; t < 3; ++t) {
    double y[3], out[3];
    kg_remove_g_sensitivity(raw, f, temps[t], y);
    kg_correct(KG_GYRO, y, temps[t], out);
    printf("%.17g %.17g %.17g\n", out[0], out[1], out[2]);
  }
  return 0;
}
)";
  const std::string bin = (dir / "main").string();
  const std::string cmd = "cc -std=c99 -Wall -Wextra -Werror -pedantic -o " + bin + " " +
                          (dir / "main.c").string() + " && " + bin + " > " +
                          (dir / "out.txt").string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  std::ifstream in(dir / "out.txt");
  const Compensator comp(m);
  for (double t : {-60.0, 33.0, 95.0}) {
    Eigen::Vector3d got;
    in >> got[0] >> got[1] >> got[2];
    const Eigen::Vector3d want =
        comp.ApplyGyro(Eigen::Vector3d(12, -250, 30), Eigen::Vector3d(1.5, -9, 3), t);
    EXPECT_LT((got - want).norm(), 1e-12 * want.norm() + 1e-15) << t;
  }
}

}  // namespace
}  // namespace chambercal
