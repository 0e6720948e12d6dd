#include "datasets/fixture_motion.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

#include "core/error.h"
#include "core/text_util.h"

namespace chambercal {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
// Peak of ds/du for the quintic smooth step (at u = 1/2).
constexpr double kSmoothStepPeak = 1.875;

long long Samples(double duration_s, double rate_hz) {
  return std::max<long long>(1, std::llround(duration_s * rate_hz));
}

// Signed rate about `up` [rad/s] of a plan pose.
double RateAboutUp(const Pose& p) { return p.rate_dps.dot(p.up) * kDeg; }

}  // namespace

double SmoothStep(double u) { return u * u * u * (10.0 + u * (-15.0 + 6.0 * u)); }

double SmoothStepDerivative(double u) {
  const double w = u * (1.0 - u);
  return 30.0 * w * w;
}

Eigen::Vector3d RotateVector(const Eigen::Vector3d& r, const Eigen::Vector3d& v) {
  const double angle = r.norm();
  if (angle < 1e-300) return v;
  return Eigen::AngleAxisd(angle, r / angle) * v;
}

void CheckPlanForSimulation(const PosePlan& plan) {
  if (plan.poses.empty()) {
    ThrowInput({"pose plan", 0, 0}, "pose plan has no poses", "give at least one pose");
  }
  for (const Pose& p : plan.poses) {
    if (!(std::abs(p.up.norm() - 1.0) < 1e-6)) {
      ThrowInput({"pose plan", 0, 0},
                 "up vector of pose " + std::to_string(p.id) + " is not a unit vector",
                 "give |up| = 1");
    }
    const Eigen::Vector3d off_axis = p.rate_dps - p.rate_dps.dot(p.up) * p.up;
    if (off_axis.norm() > 1e-6 * std::max(1.0, p.rate_dps.norm())) {
      ThrowInput({"pose plan", 0, 0},
                 "pose " + std::to_string(p.id) + " turns about an axis other than its up axis (" +
                     FormatDouble(off_axis.norm()) + " deg/s off axis)",
                 "the simulated rate table spins about the up axis; give rate = r * up");
    }
  }
}

std::vector<FixtureSegment> BuildTumble(const PosePlan& plan, const FixtureOptions& options,
                                        double rate_hz, const Eigen::Vector3d& home_up) {
  CheckPlanForSimulation(plan);
  std::vector<FixtureSegment> out;
  Eigen::Vector3d up = home_up.normalized();
  double rate = 0;  // current rate about `up` [rad/s]

  auto hold = [&](double duration_s, int label) {
    FixtureSegment s;
    s.kind = FixtureSegment::kHold;
    s.samples = Samples(duration_s, rate_hz);
    s.label = label;
    s.up0 = up;
    s.rate0 = s.rate1 = rate;
    out.push_back(s);
  };
  auto spin_to = [&](double new_rate) {
    FixtureSegment s;
    s.kind = FixtureSegment::kSpin;
    s.samples = Samples(options.spin_s, rate_hz);
    s.up0 = up;
    s.rate0 = rate;
    s.rate1 = new_rate;
    out.push_back(s);
    rate = new_rate;
  };
  auto move_to = [&](const Eigen::Vector3d& target) {
    const Eigen::Vector3d cross = up.cross(target);
    const double angle = std::atan2(cross.norm(), up.dot(target));
    if (angle < 1e-12) {
      up = target;
      return;
    }
    Eigen::Vector3d axis;
    if (cross.norm() > 1e-9) {
      axis = cross.normalized();
    } else {
      // Opposite directions: any axis perpendicular to up will do; take the
      // one built from the coordinate axis least aligned with up.
      Eigen::Index i;
      up.cwiseAbs().minCoeff(&i);
      axis = up.cross(Eigen::Vector3d::Unit(i)).normalized();
    }
    FixtureSegment s;
    s.kind = FixtureSegment::kRotate;
    const double duration =
        std::max(options.min_move_s, kSmoothStepPeak * angle / (options.move_rate_dps * kDeg));
    s.samples = Samples(duration, rate_hz);
    s.up0 = up;
    // exp(-phi) takes up0 to target, i.e. a turn by +angle about `axis`.
    s.phi = -angle * axis;
    out.push_back(s);
    up = target;
  };

  // A known-angle rotation of the plan (PosePlan::rotations) from the pose
  // before: the turn by angle about its axis, as fast as a move of that angle.
  auto turn_by = [&](const PlanRotation& r) {
    const double angle = std::abs(r.angle_deg) * kDeg;
    FixtureSegment s;
    s.kind = FixtureSegment::kRotate;
    s.samples = Samples(
        std::max(options.min_move_s, kSmoothStepPeak * angle / (options.move_rate_dps * kDeg)),
        rate_hz);
    s.up0 = up;
    s.phi = r.angle_deg * kDeg * r.axis;
    out.push_back(s);
    up = RotateVector(-s.phi, up);
  };
  const Pose* before = nullptr;
  for (const Pose& p : plan.poses) {
    if (rate != 0) spin_to(0);
    const PlanRotation* turn = nullptr;
    for (const PlanRotation& r : plan.rotations) {
      if (before && r.from == before->id && r.to == p.id) turn = &r;
    }
    if (turn) {
      turn_by(*turn);
    } else {
      move_to(p.up);
    }
    before = &p;
    const double target_rate = RateAboutUp(p);
    if (target_rate != 0) spin_to(target_rate);
    hold(options.settle_s, -1);
    hold(options.hold_s, p.id);
  }
  if (rate != 0) spin_to(0);
  move_to(home_up.normalized());
  hold(options.settle_s, -1);
  return out;
}

long long TotalSamples(const std::vector<FixtureSegment>& segments) {
  long long n = 0;
  for (const auto& s : segments) n += s.samples;
  return n;
}

FixtureState EvaluateSegment(const FixtureSegment& segment, long long k, double rate_hz) {
  FixtureState st;
  st.label = segment.label;
  const double u = static_cast<double>(k) / static_cast<double>(segment.samples);
  switch (segment.kind) {
    case FixtureSegment::kHold:
      st.up = segment.up0;
      st.omega = segment.rate0 * segment.up0;
      break;
    case FixtureSegment::kSpin: {
      const double r = segment.rate0 + (segment.rate1 - segment.rate0) * SmoothStep(u);
      st.up = segment.up0;
      st.omega = r * segment.up0;
      break;
    }
    case FixtureSegment::kRotate: {
      const double duration_s = static_cast<double>(segment.samples) / rate_hz;
      st.up = RotateVector(-SmoothStep(u) * segment.phi, segment.up0);
      st.omega = (SmoothStepDerivative(u) / duration_s) * segment.phi;
      break;
    }
  }
  return st;
}

}  // namespace chambercal
