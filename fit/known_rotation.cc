#include "fit/known_rotation.h"

#include <Eigen/Geometry>
#include <cmath>

#include "fit/fit_util.h"
#include "fit/rotation.h"

namespace chambercal {
namespace {

constexpr double kRadPerDeg = 3.14159265358979323846 / 180.0;

// The plan rotation a motion segment of `plateau` follows, or null.
const PlanRotation* RotationOf(const PosePlan& plan, const Plateau& plateau,
                               const MotionSegment& seg) {
  const int n = static_cast<int>(plateau.poses.size());
  if (seg.from < 0 || seg.to < 0 || seg.from >= n || seg.to >= n) return nullptr;
  const int from = plateau.poses[static_cast<size_t>(seg.from)].pose;
  const int to = plateau.poses[static_cast<size_t>(seg.to)].pose;
  for (const PlanRotation& r : plan.rotations) {
    if (r.from == from && r.to == to) return &r;
  }
  return nullptr;
}

// The specific force a turn's pose stands for [m/s^2, platform frame]: the
// up vector u0 of the pose before the turn, seen after a body turn by phi
// about the axis as Exp(-phi axis) u0 (as the plan check states it), times
// g, averaged with the trapezoid weights `w` of the samples. The angle at
// each sample comes from the raw output: (y - b0) with b0 the pose before's
// mean is K inv(T) a phi'(t) during a fixed-axis turn, so its projection on
// the turn's total sum_j (y_mid_j - b0) dt_j is phi'(t) / theta whatever K
// and T are.
Eigen::Vector3d TurnSpecificForce(const PlanRotation& r, const Eigen::Vector3d& u0,
                                  const Eigen::Vector3d& b0, const RateIntervals& iv,
                                  const std::vector<double>& w, double gravity_mps2) {
  Eigen::Vector3d total = Eigen::Vector3d::Zero();
  for (size_t j = 0; j < iv.dt_s.size(); ++j) total += (iv.y_mid[j] - b0) * iv.dt_s[j];
  const double theta = kRadPerDeg * r.angle_deg;
  Eigen::Vector3d f = w[0] * u0;
  double phi = 0;
  for (size_t j = 0; j < iv.dt_s.size(); ++j) {
    phi += theta * (iv.y_mid[j] - b0).dot(total) / total.squaredNorm() * iv.dt_s[j];
    f += w[j + 1] * (Eigen::AngleAxisd(-phi, r.axis) * u0);
  }
  return gravity_mps2 * f;
}

}  // namespace

size_t AppendKnownRotations(const PosePlan& plan, const Plateau& plateau, double gravity_mps2,
                            std::vector<PoseObservation>* obs) {
  if (plan.rotations.empty()) return 0;
  std::vector<Eigen::Matrix3d> covs;
  std::vector<long long> ns;
  for (const PoseObservation& p : *obs) {
    covs.push_back(p.sample_cov);
    ns.push_back(p.n_samples);
  }
  const Eigen::Matrix3d static_sample_cov = fit_internal::PooledCovariance(covs, ns);
  const size_t before = obs->size();
  for (const MotionSegment& seg : plateau.motion) {
    const PlanRotation* r = RotationOf(plan, plateau, seg);
    if (!r || seg.t_s.size() < 2) continue;
    std::vector<Eigen::Vector3d> y(seg.t_s.size());
    for (size_t j = 0; j < y.size(); ++j) y[j] = {seg.gyro[0][j], seg.gyro[1][j], seg.gyro[2][j]};
    const RateIntervals iv = MakeRateIntervals(seg.t_s, y);
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    // Trapezoid weight of each sample: half of each interval it bounds.
    std::vector<double> w(seg.t_s.size(), 0.0);
    for (size_t j = 0; j < iv.dt_s.size(); ++j) {
      sum += iv.y_mid[j] * iv.dt_s[j];
      w[j] += 0.5 * iv.dt_s[j] / iv.duration_s;
      w[j + 1] += 0.5 * iv.dt_s[j] / iv.duration_s;
    }
    double w2 = 0;
    for (double v : w) w2 += v * v;
    PoseObservation o;
    o.pose = r->to;
    o.s_true_si = (kRadPerDeg * r->angle_deg / iv.duration_s) * r->axis;
    o.mean = sum / iv.duration_s;
    o.sample_cov = static_sample_cov;
    o.n_samples = static_cast<long long>(std::floor(1.0 / w2));
    const Eigen::Vector3d u0 = plan.poses[static_cast<size_t>(plan.Find(r->from))].up;
    o.force_si = TurnSpecificForce(*r, u0, plateau.poses[static_cast<size_t>(seg.from)].mean[1], iv,
                                   w, gravity_mps2);
    obs->push_back(o);
  }
  return obs->size() - before;
}

}  // namespace chambercal
