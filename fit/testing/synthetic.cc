#include "fit/testing/synthetic.h"

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "core/gravity.h"
#include "fit/rotation.h"

namespace chambercal::testing {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Rotation taking unit vector `from` onto `to` (shortest turn).
Eigen::Matrix3d Align(const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
  const Eigen::Vector3d axis = from.cross(to);
  const double s = axis.norm(), c = from.dot(to);
  if (s < 1e-12) {
    if (c > 0) return Eigen::Matrix3d::Identity();
    // Half turn about any axis orthogonal to `from`.
    Eigen::Vector3d ortho = from.unitOrthogonal();
    return ExpSO3(kPi * ortho);
  }
  return ExpSO3(std::atan2(s, c) * axis / s);
}

double SmoothStepRate(double u) { return 30 * u * u - 60 * u * u * u + 30 * u * u * u * u; }

}  // namespace

std::vector<Eigen::Matrix3d> OrientationsFromPlan(const PosePlan& plan, uint64_t yaw_seed) {
  std::mt19937_64 rng(yaw_seed);
  std::uniform_real_distribution<double> yaw(0, 2 * kPi);
  std::vector<Eigen::Matrix3d> out;
  for (const Pose& p : plan.poses) {
    // R maps the platform's up onto world z; then a yaw about world z.
    const Eigen::Matrix3d r0 = Align(p.up.normalized(), Eigen::Vector3d::UnitZ());
    out.push_back(ExpSO3(yaw(rng) * Eigen::Vector3d::UnitZ()) * r0);
  }
  return out;
}

SyntheticPlateau SimulateReferenceFree(const SensorParams& accel, const SensorParams& gyro,
                                       const std::vector<Eigen::Matrix3d>& world_from_platform,
                                       const SyntheticOptions& o, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0, 1);
  const double dt = 1.0 / o.rate_hz;
  auto stage = [&](Eigen::Vector3d v, const Eigen::Vector3d& sigma) {
    for (int i = 0; i < 3; ++i) {
      v[i] += sigma[i] * normal(rng);
      if (o.round_to_counts) v[i] = std::round(v[i]);
    }
    return v;
  };
  SyntheticPlateau out;
  out.data.gravity_mps2 = o.gravity_mps2;
  out.plateau.index = 0;
  out.plateau.direction = PlateauDirection::kFirst;
  out.plateau.temp_known = false;
  long long sample = 0;
  Eigen::Vector3d last_gyro = Eigen::Vector3d::Zero();
  for (size_t k = 0; k < world_from_platform.size(); ++k) {
    const Eigen::Matrix3d& r = world_from_platform[k];
    const Eigen::Vector3d up = r.transpose() * Eigen::Vector3d::UnitZ();
    out.up.push_back(up);
    if (k > 0) {
      // Turn from the previous orientation; sample 0 is the previous static's
      // last sample, sample L the next static's first.
      const Eigen::Vector3d phi = LogSO3(world_from_platform[k - 1].transpose() * r);
      const double duration =
          std::max(o.min_move_s, 1.875 * phi.norm() / (o.peak_rate_dps * kPi / 180));
      const long long len = std::max<long long>(2, std::llround(duration * o.rate_hz));
      MotionSegment seg;
      seg.from = static_cast<int>(k - 1);
      seg.to = static_cast<int>(k);
      std::vector<double> t;
      std::vector<Eigen::Vector3d> y;
      t.push_back(static_cast<double>(sample - 1) * dt);
      y.push_back(last_gyro);
      const double total = static_cast<double>(len) * dt;
      for (long long j = 1; j < len; ++j) {
        const Eigen::Vector3d omega = phi * SmoothStepRate(static_cast<double>(j) / len) / total;
        t.push_back(static_cast<double>(sample - 1 + j) * dt);
        y.push_back(stage(gyro.Predict(omega), o.gyro_sigma));
      }
      sample += len - 1;
      // The next static's first sample (at rest) closes the motion.
      last_gyro = stage(gyro.Predict(Eigen::Vector3d::Zero()), o.gyro_sigma);
      t.push_back(static_cast<double>(sample) * dt);
      y.push_back(last_gyro);
      MotionObservation mo;
      mo.from = seg.from;
      mo.to = seg.to;
      mo.train = !o.even_odd_split || k % 2 == 0;
      mo.intervals = MakeRateIntervals(t, y);
      out.data.motions.push_back(std::move(mo));
      seg.t_s = t;
      for (int i = 0; i < 3; ++i) {
        for (const auto& v : y) seg.gyro[i].push_back(v[i]);
      }
      out.plateau.motion.push_back(std::move(seg));
    }
    // Static interval: sample `sample` (already drawn for k > 0) onwards.
    StaticObservation st;
    st.id = static_cast<int>(k);
    st.train = !o.even_odd_split || k % 2 == 0;
    st.n_samples = o.static_samples;
    std::array<Eigen::Vector3d, 2> sum{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
    std::array<Eigen::Matrix3d, 2> sum2{Eigen::Matrix3d::Zero(), Eigen::Matrix3d::Zero()};
    std::array<Eigen::Vector3d, 2> first{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
    for (int i = 0; i < o.static_samples; ++i) {
      const Eigen::Vector3d a = stage(accel.Predict(o.gravity_mps2 * up), o.accel_sigma);
      const Eigen::Vector3d g = (i == 0 && k > 0)
                                    ? last_gyro
                                    : stage(gyro.Predict(Eigen::Vector3d::Zero()), o.gyro_sigma);
      if (i == 0) first = {a, g};
      // Shifted sums for a stable covariance.
      const std::array<Eigen::Vector3d, 2> d{a - first[0], g - first[1]};
      for (int s = 0; s < 2; ++s) {
        sum[s] += d[s];
        sum2[s] += d[s] * d[s].transpose();
      }
      last_gyro = g;
    }
    const double n = o.static_samples;
    PoseStats ps;
    ps.pose = -1;
    ps.n_samples = o.static_samples;
    ps.t_start_s = static_cast<double>(sample) * dt;
    ps.t_end_s = static_cast<double>(sample + o.static_samples - 1) * dt;
    for (int s = 0; s < 2; ++s) {
      st.mean[s] = first[s] + sum[s] / n;
      st.sample_cov[s] = (sum2[s] - sum[s] * sum[s].transpose() / n) / (n - 1);
      ps.mean[s] = st.mean[s];
      ps.cov[s] = st.sample_cov[s];
    }
    sample += o.static_samples;
    out.data.statics.push_back(st);
    out.plateau.poses.push_back(ps);
  }
  return out;
}

PlateausArtifact SimulateReferenceFreePlateaus(
    const SensorParams& accel, const SensorParams& gyro,
    const std::vector<Eigen::Matrix3d>& world_from_platform, const SyntheticOptions& options,
    uint64_t seed) {
  PlateausArtifact a;
  a.unit_id = "synthetic";
  a.gravity_mps2 = options.gravity_mps2;
  a.summary.rate_hz = options.rate_hz;
  SyntheticPlateau s = SimulateReferenceFree(accel, gyro, world_from_platform, options, seed);
  a.plateaus.push_back(std::move(s.plateau));
  return a;
}

SensorParams ExampleAccel() {
  SensorParams p;
  p.k = Eigen::Vector3d(26.3, 25.9, 26.1);
  p.b = Eigen::Vector3d(4.0, -3.0, 9.0);
  p.alpha << 0.004, -0.006, 0.003, 0.008, -0.002, 0.005;
  return p;
}

std::vector<PoseObservation> ObservePoses(const SensorParams& truth, const PosePlan& plan,
                                          double sigma, int n, std::mt19937_64& rng,
                                          const std::optional<Eigen::Vector3d>& lever_arm_m) {
  std::normal_distribution<double> normal(0, 1);
  std::vector<PoseObservation> out;
  for (const Pose& pose : plan.poses) {
    PoseObservation o;
    o.pose = pose.id;
    o.s_true_si = kStandardGravity * pose.up;
    o.mean = truth.Predict(o.s_true_si);
    if (lever_arm_m) {
      o.lever = LeverArmJacobian(pose.rate_dps * (kPi / 180));
      o.mean = truth.Predict(o.s_true_si + o.lever * *lever_arm_m);
    }
    for (int i = 0; i < 3; ++i) o.mean[i] += sigma / std::sqrt(n) * normal(rng);
    o.sample_cov = sigma * sigma * Eigen::Matrix3d::Identity();
    o.n_samples = n;
    o.train = pose.id % 2 == 0;
    out.push_back(o);
  }
  return out;
}

}  // namespace chambercal::testing
