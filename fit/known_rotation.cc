#include "fit/known_rotation.h"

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

}  // namespace

size_t AppendKnownRotations(const PosePlan& plan, const Plateau& plateau,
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
    obs->push_back(o);
  }
  return obs->size() - before;
}

}  // namespace chambercal
