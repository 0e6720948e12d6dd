#include "report/testing/synthetic.h"

#include <cmath>
#include <cstdint>

namespace chambercal::report::testing {
namespace {

constexpr double kG = 9.80665;
constexpr double kRadToDeg = 180.0 / M_PI;

// Small deterministic generator (std::normal_distribution is not specified
// bit for bit across standard libraries).
class Rng {
 public:
  explicit Rng(unsigned seed) : state_(0x9E3779B97F4A7C15ull ^ seed) {}
  double Uniform() {
    state_ ^= state_ << 13;
    state_ ^= state_ >> 7;
    state_ ^= state_ << 17;
    return static_cast<double>(state_ >> 11) * (1.0 / 9007199254740992.0);
  }
  double Normal() {
    const double u1 = std::max(1e-300, Uniform()), u2 = Uniform();
    return std::sqrt(-2 * std::log(u1)) * std::cos(2 * M_PI * u2);
  }

 private:
  std::uint64_t state_;
};

// Truth: per parameter c0 + c1 dT + c2 dT^2.
struct Truth {
  std::array<std::array<double, 3>, kNumParams> c{};
  ParamVector At(double dt) const {
    ParamVector v;
    for (int i = 0; i < kNumParams; ++i) v[i] = c[i][0] + dt * (c[i][1] + dt * c[i][2]);
    return v;
  }
};

Truth AccelTruth(double bias_scale) {
  Truth t;
  const double k = 16384.0 / kG;  // counts per m/s^2
  const double dk[3] = {1.004, 0.997, 1.011};
  const double tc_ppm[3] = {120, -80, 150};
  const double bias_mg[3] = {35 * bias_scale, -22, 48};
  const double drift_mg[3] = {0.30, -0.18, 0.45};
  for (int a = 0; a < 3; ++a) {
    const double ka = k * dk[a];
    t.c[kKx + a] = {ka, ka * tc_ppm[a] * 1e-6, ka * 0.4e-6};
    const double counts_per_mg = ka * kG / 1000;
    t.c[kBx + a] = {bias_mg[a] * counts_per_mg, drift_mg[a] * counts_per_mg, 0.002 * counts_per_mg};
  }
  const double alpha_mrad[6] = {4.1, -2.7, 1.3, -6.2, 3.3, 0.8};
  for (int j = 0; j < 6; ++j) t.c[kAlphaXY + j] = {alpha_mrad[j] * 1e-3, 2e-6 * (j - 2.5), 0};
  return t;
}

Truth GyroTruth() {
  Truth t;
  const double k = 131.0 * kRadToDeg;  // counts per rad/s
  const double dk[3] = {0.995, 1.006, 1.002};
  const double tc_ppm[3] = {-250, 180, 90};
  const double bias_dps[3] = {1.6, -2.4, 0.7};
  const double drift_dps[3] = {0.040, -0.025, 0.060};
  for (int a = 0; a < 3; ++a) {
    const double ka = k * dk[a];
    t.c[kKx + a] = {ka, ka * tc_ppm[a] * 1e-6, 0};
    const double counts_per_dps = ka / kRadToDeg;
    t.c[kBx + a] = {bias_dps[a] * counts_per_dps, drift_dps[a] * counts_per_dps,
                    -0.0002 * counts_per_dps};
  }
  const double alpha_mrad[6] = {-3.0, 5.5, 2.2, -1.1, 7.4, -4.6};
  for (int j = 0; j < 6; ++j) t.c[kAlphaXY + j] = {alpha_mrad[j] * 1e-3, -3e-6 * (j - 2), 0};
  return t;
}

// 1σ of a per-plateau estimate of each parameter.
ParamVector FitSigma(const Truth& t, Sensor s) {
  ParamVector sd;
  for (int a = 0; a < 3; ++a) {
    const double k = t.c[kKx + a][0];
    if (s == Sensor::kAccel) {
      sd[kKx + a] = k * 40e-6;
      sd[kBx + a] = 0.25 * k * kG / 1000;  // 0.25 mg
    } else {
      sd[kKx + a] = k * 80e-6;
      sd[kBx + a] = 0.02 * k / kRadToDeg;  // 0.02 °/s
    }
  }
  for (int j = 0; j < 6; ++j) sd[kAlphaXY + j] = s == Sensor::kAccel ? 0.06e-3 : 0.12e-3;
  return sd;
}

}  // namespace

SyntheticUnit MakeSyntheticUnit(const SyntheticOptions& o) {
  SyntheticUnit u;
  Rng rng(o.seed);
  const double t_ref = 25;
  const std::array<Truth, 2> truth = {AccelTruth(o.accel_bias_scale), GyroTruth()};
  const PosePlan plan = DefaultPosePlan(90);
  const double g_local = 9.80925;

  // ---- plateaus and trace
  PlateausArtifact& pa = u.plateaus;
  pa.unit_id = o.unit_id;
  pa.sensor_profile = o.sensor_profile;
  pa.metadata = o.metadata;
  pa.gravity_mps2 = g_local;
  pa.plan = plan;
  const double ramp_s = 1800, soak_s = 1200, pose_s = 40, move_s = 8;
  double t = 0, temp = 22;
  const double tau_thermal = 600;  // first-order lag of the sensor [s]
  auto advance = [&](double target, double duration) {
    const double dt = 30;
    for (double e = 0; e < duration; e += dt) {
      temp += (target - temp) * (1 - std::exp(-dt / tau_thermal));
      t += dt;
      pa.trace_t_s.push_back(t);
      pa.trace_temp_c.push_back(temp + 0.02 * rng.Normal());
    }
  };
  pa.trace_t_s.push_back(0);
  pa.trace_temp_c.push_back(temp);
  for (size_t k = 0; k < o.setpoints_c.size(); ++k) {
    const double sp = o.setpoints_c[k];
    advance(sp, ramp_s);
    advance(sp, soak_s);
    Plateau p;
    p.index = static_cast<int>(k);
    p.direction = k == 0 ? PlateauDirection::kFirst
                         : (sp > o.setpoints_c[k - 1] ? PlateauDirection::kHeating
                                                      : PlateauDirection::kCooling);
    p.t_start_s = t;
    double tmin = 1e9, tmax = -1e9, tsum = 0;
    for (const Pose& pose : plan.poses) {
      PoseStats st;
      st.pose = pose.id;
      st.t_start_s = t + move_s;
      advance(sp, move_s + pose_s);
      st.t_end_s = t;
      st.temp_c = temp;
      st.n_samples = static_cast<long long>(pose_s * 100);
      for (Sensor s : kSensors) {
        const int si = static_cast<int>(s);
        const SensorParams sp_at = SensorParams::FromVector(truth[si].At(temp - t_ref));
        const Eigen::Vector3d input = s == Sensor::kAccel
                                          ? Eigen::Vector3d(pose.up * g_local)
                                          : Eigen::Vector3d(pose.rate_dps / kRadToDeg);
        st.mean[si] = sp_at.Predict(input);
        st.cov[si] = Eigen::Matrix3d::Identity() * (s == Sensor::kAccel ? 40.0 : 9.0);
      }
      tmin = std::min(tmin, temp);
      tmax = std::max(tmax, temp);
      tsum += temp;
      p.poses.push_back(st);
    }
    p.t_end_s = t;
    p.temp_c = tsum / static_cast<double>(plan.poses.size());
    p.temp_min_c = tmin;
    p.temp_max_c = tmax;
    if (o.with_noise) {
      NoiseStats n;
      n.t_start_s = p.poses[0].t_start_s;
      n.t_end_s = p.poses[0].t_end_s;
      for (Sensor s : kSensors) {
        const int si = static_cast<int>(s);
        AllanCurve& c = n.sensor[si];
        for (int a = 0; a < 3; ++a) {
          const double k = truth[si].c[kKx + a][0];
          // White noise N [out/√Hz], bias instability B [out], rate random walk K.
          const double N = s == Sensor::kAccel ? (380 + 25 * a) * 1e-6 * kG * k
                                               : (0.0045 + 0.0004 * a) / kRadToDeg * k;
          const double B = s == Sensor::kAccel ? (60 + 10 * a) * 1e-6 * kG * k
                                               : (25.0 + 4 * a) / 3600 / kRadToDeg * k;
          const double K = N * 0.002;
          c.white_noise_density[a] = N;
          c.bias_instability[a] = B;
          c.adev[a].clear();
          for (int j = 0; j <= 30; ++j) {
            const double tau = 0.01 * std::pow(10.0, j / 6.0);
            if (a == 0) c.tau_s.push_back(tau);
            const double v = std::sqrt(N * N / tau + 0.44 * B * B + K * K * tau / 3);
            c.adev[a].push_back(v * (1 + 0.02 * rng.Normal() * std::sqrt(tau / 10 + 0.1)));
          }
        }
      }
      p.noise = n;
    }
    pa.plateaus.push_back(std::move(p));
  }
  advance(22, ramp_s);
  pa.summary.files = {o.unit_id + "_sweep.csv"};
  pa.summary.rate_hz = 100;
  pa.summary.duration_s = t;
  pa.summary.rows_read = static_cast<long long>(t * 100);
  pa.summary.rows_used =
      static_cast<long long>(o.setpoints_c.size() * plan.poses.size() * pose_s * 100);
  pa.summary.rejected = {{"moving", 181234}, {"not settled", 5120}, {"saturated", 12}};

  // ---- per-plateau fits
  FitArtifact& fa = u.fit;
  fa.unit_id = o.unit_id;
  fa.gravity_mps2 = g_local;
  for (const Plateau& p : pa.plateaus) {
    PlateauFit pf;
    pf.plateau = p.index;
    pf.temp_c = p.temp_c;
    pf.direction = p.direction;
    for (Sensor s : kSensors) {
      const int si = static_cast<int>(s);
      SensorFit& f = pf.sensor[si];
      const ParamVector sd = FitSigma(truth[si], s);
      const ParamVector exact = truth[si].At(p.temp_c - t_ref);
      for (int i = 0; i < kNumParams; ++i) f.params[i] = exact[i] + sd[i] * rng.Normal();
      f.covariance = sd.cwiseProduct(sd).asDiagonal();
      f.crb = f.covariance * 0.9;
      const bool bad = p.index == o.not_converged_plateau;
      f.converged = !bad;
      f.status = bad ? "maximum iterations reached (100)" : "converged";
      f.iterations = bad ? 100 : 6 + p.index % 3;
      if (bad) {
        // A diverged estimate: far off.
        f.params[kBx] *= 3;
        f.params[kKy] *= 1.02;
        f.params[kAlphaXZ] += 0.05;
      }
      const double noise_si = s == Sensor::kAccel ? 0.8e-3 * kG : 0.03 / kRadToDeg;
      const double raw_si = s == Sensor::kAccel ? 45e-3 * kG : 2.2 / kRadToDeg;
      double ss_tr = 0, ss_te = 0, rs_tr = 0, rs_te = 0;
      int n_tr = 0, n_te = 0;
      for (const Pose& pose : plan.poses) {
        PoseResidual r;
        r.pose = pose.id;
        r.train = pose.id % 2 == 0;
        const double boost = pose.id == 17 ? 4.0 : 1.0;  // one poorly settled pose
        for (int a = 0; a < 3; ++a) {
          r.residual_si[a] =
              noise_si * boost * (r.train ? 0.8 : 1.1) * rng.Normal() * (bad ? 6 : 1);
          r.raw_residual_si[a] = raw_si * (1 + 0.3 * rng.Normal());
        }
        r.outlier = boost > 1 && s == Sensor::kAccel;
        (r.train ? ss_tr : ss_te) += r.residual_si.squaredNorm();
        (r.train ? rs_tr : rs_te) += r.raw_residual_si.squaredNorm();
        (r.train ? n_tr : n_te) += 1;
        f.residuals.push_back(r);
      }
      f.rms_train_si = std::sqrt(ss_tr / n_tr);
      f.rms_test_si = std::sqrt(ss_te / n_te);
      f.rms_raw_train_si = std::sqrt(rs_tr / n_tr);
      f.rms_raw_test_si = std::sqrt(rs_te / n_te);
      f.cost = 3.0 * n_tr * (bad ? 40 : 1);
    }
    fa.plateaus.push_back(std::move(pf));
  }

  // ---- thermal model: the truth's polynomials with a plausible covariance
  ThermalModel& m = u.model;
  m.unit_id = o.unit_id;
  m.t_ref_c = t_ref;
  m.t_min_c = 1e9;
  m.t_max_c = -1e9;
  for (const Plateau& p : pa.plateaus) {
    m.t_min_c = std::min(m.t_min_c, p.temp_c);
    m.t_max_c = std::max(m.t_max_c, p.temp_c);
  }
  m.criterion = "loo";
  const double n_plateaus = static_cast<double>(pa.plateaus.size());
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const ParamVector sd = FitSigma(truth[si], s);
    for (int i = 0; i < kNumParams; ++i) {
      ParamPolynomial& poly = m.params[si][i];
      const auto& c = truth[si].c[i];
      poly.order = c[2] != 0 ? 2 : 1;
      poly.coeffs.assign(c.begin(), c.begin() + poly.order + 1);
      const int n = poly.order + 1;
      poly.covariance = Eigen::MatrixXd::Zero(n, n);
      // Coefficient variances of a least-squares fit over ±62.5 °C with
      // n_plateaus points: var(c_j) ~ sd^2 / n / (range^j)^2 (order of magnitude).
      const double range = 62.5;
      for (int j = 0; j < n; ++j) {
        poly.covariance(j, j) = sd[i] * sd[i] / n_plateaus * std::pow(range, -2.0 * j) * (1 + j);
      }
      if (n >= 3)
        poly.covariance(0, 2) = poly.covariance(2, 0) =
            -0.5 * std::sqrt(poly.covariance(0, 0) * poly.covariance(2, 2));
      poly.loo_rms = sd[i] * 1.1;
      poly.chi2 = n_plateaus - n;
      poly.dof = static_cast<int>(n_plateaus) - n;
    }
  }
  return u;
}

}  // namespace chambercal::report::testing
