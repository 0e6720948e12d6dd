// Pose plan: the orientations and rate-table rates the fixture holds.
//
// CSV, header `pose,up_x,up_y,up_z,rate_x_dps,rate_y_dps,rate_z_dps`; `up` is the
// unit vector opposite to gravity in the platform frame, `rate` the rate
// table's angular velocity in the platform frame [deg/s] (0 for static poses).
//
// Known-angle rotations (Ferraris et al. 1995; a lab without a rate table):
// optional rows
//   rotation,<from_pose>,<to_pose>,<axis_x>,<axis_y>,<axis_z>,<angle_deg>
// say that between the static poses from_pose and to_pose (consecutive runs
// of the log) the fixture turns by angle_deg about the fixed axis `axis`
// (unit, platform frame, right-hand sense; by hand, at any varying rate),
// e.g. `rotation,4,4,1,0,0,360` for one full turn about x that starts and
// ends on the +z face. The plan's up vectors must agree:
// up_to = Exp(-angle axis) up_from within 0.01. Plans without such rows
// read as before.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

namespace chambercal {

struct Pose {
  int id = 0;
  Eigen::Vector3d up = Eigen::Vector3d::UnitZ();          // unit, platform frame
  Eigen::Vector3d rate_dps = Eigen::Vector3d::Zero();     // platform frame [deg/s]
  bool IsStatic() const { return rate_dps.isZero(0.0); }
};

// A known-angle rotation row of the plan.
struct PlanRotation {
  int from = 0, to = 0;                             // static pose ids
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  // unit, platform frame
  double angle_deg = 0;                             // right-hand sense about axis
};

struct PosePlan {
  std::vector<Pose> poses;
  std::vector<PlanRotation> rotations;  // in file order
  // Index into `poses` of the pose with this id, or -1.
  int Find(int id) const;
};

// Reads and validates a pose plan (unique non-negative ids, |up| = 1 within
// 1e-3, rotations between static poses whose up vectors they relate;
// `path` is used in error messages). Throws chambercal::Error.
PosePlan ParsePosePlan(const std::string& text, const std::string& path);
PosePlan ReadPosePlan(const std::string& path);
std::string FormatPosePlan(const PosePlan& plan);

// Throws kInput (naming `path`, line `line`) unless `r` turns between two
// static poses of `plan` with a unit axis, a finite non-zero angle and up
// vectors that agree with it (the rule ParsePosePlan applies).
void CheckPlanRotation(const PosePlan& plan, const PlanRotation& r, const std::string& path,
                       long long line);

// The default 27-pose plan (ids 0..26):
//   0-5   the six faces +x -x +y -y +z -z, static;
//   6-11  the same faces turning at `rate_dps` about the up axis (so gravity
//         stays fixed in the platform frame while the gyroscope sees +-rate
//         on each axis);
//   12-19 the eight cube corners, static;
//   20-25 six cube edges turning at `rate_dps` about the up axis;
//   26    +z static again (repeatability).
// With the default even/odd split (see fit/), the 14 even ids train and the
// 13 odd ids test, and each half determines all 24 parameters.
PosePlan DefaultPosePlan(double rate_dps);

}  // namespace chambercal
