// Pose plan: the orientations and rate-table rates the fixture holds.
//
// CSV, header `pose,up_x,up_y,up_z,rate_x_dps,rate_y_dps,rate_z_dps`; `up` is the
// unit vector opposite to gravity in the platform frame, `rate` the rate
// table's angular velocity in the platform frame [deg/s] (0 for static poses).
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

struct PosePlan {
  std::vector<Pose> poses;
  // Index into `poses` of the pose with this id, or -1.
  int Find(int id) const;
};

// Reads and validates a pose plan (unique non-negative ids, |up| = 1 within
// 1e-3; `path` is used in error messages). Throws chambercal::Error.
PosePlan ParsePosePlan(const std::string& text, const std::string& path);
PosePlan ReadPosePlan(const std::string& path);
std::string FormatPosePlan(const PosePlan& plan);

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
