// Motion of the tumble / rate-table fixture through a pose plan.
//
// Only two quantities reach the sensors, both in the platform frame:
//   up(t)    the unit vector opposite to gravity (accelerometer input g * up),
//   omega(t) the platform's body rate [rad/s] (gyroscope input).
// They are kept consistent: d(up)/dt = -omega x up (a world-fixed vector seen
// from the rotating platform), so integrating the gyroscope reproduces the
// accelerometer's direction. The sensors sit at the centre of rotation (no
// centripetal or tangential acceleration) and the Earth's rate is not modelled.
//
// Between poses the platform turns about a fixed body axis by the shortest
// rotation taking the current up to the next one: R(u) = R0 exp(s(u) phi), with
// the quintic smooth step s(u) = 10u^3 - 15u^4 + 6u^5 (zero rate and angular
// acceleration at both ends). Rate-table poses spin up about the up axis with
// the same smooth step on the rate, hold it, and spin down again; since they
// spin about up, gravity stays fixed in the platform frame while spinning.
// A known-angle rotation of the plan (PosePlan::rotations) between two
// consecutive poses is that turn (phi = angle axis, any angle) instead of the
// shortest move, with the same smooth step: a hand turn that starts and ends
// at rest.
//
// Every segment lasts a whole number of samples, so pose runs have exact,
// predictable lengths.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/pose_plan.h"

namespace chambercal {

struct FixtureOptions {
  // Time each pose is held settled (labelled with its id) [s].
  double hold_s = 4.0;
  // Peak angular speed of a move between two orientations [deg/s]; a move of
  // angle A lasts max(min_move_s, 1.875 * A / move_rate_dps) (1.875 is the peak
  // of ds/du of the quintic step).
  double move_rate_dps = 90.0;
  // Shortest move [s].
  double min_move_s = 0.5;
  // Duration of a rate-table spin-up or spin-down [s].
  double spin_s = 1.0;
  // Settling time after every move or spin-up, before the pose is labelled [s]
  // (labelled -1). Also inserted between poses that need no motion.
  double settle_s = 0.5;
};

// One piece of the fixture's motion, `samples` samples long, starting at
// up = up0. kRotate turns by phi (axis * angle, body frame) with the smooth
// step; kSpin changes the rate about up from rate0 to rate1 [rad/s] with the
// smooth step; kHold keeps up and rate0 constant.
struct FixtureSegment {
  enum Kind { kHold, kRotate, kSpin };
  Kind kind = kHold;
  long long samples = 0;
  int label = -1;  // pose id while settled, else -1
  Eigen::Vector3d up0 = Eigen::Vector3d::UnitZ();
  Eigen::Vector3d phi = Eigen::Vector3d::Zero();
  double rate0 = 0, rate1 = 0;  // [rad/s] about up0
};

struct FixtureState {
  Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  Eigen::Vector3d omega = Eigen::Vector3d::Zero();  // [rad/s], platform frame
  int label = -1;
};

// Checks that every rate-table pose of `plan` turns about its up axis (the
// simulator keeps gravity fixed in the platform frame while spinning); throws
// chambercal::Error (kInput) otherwise.
void CheckPlanForSimulation(const PosePlan& plan);

// The segments that take the fixture from rest at `home_up` through every pose
// of `plan` in order and back to rest at `home_up`.
std::vector<FixtureSegment> BuildTumble(const PosePlan& plan, const FixtureOptions& options,
                                        double rate_hz, const Eigen::Vector3d& home_up);

// Total samples of a segment list.
long long TotalSamples(const std::vector<FixtureSegment>& segments);

// State at sample k (0 <= k < segment.samples) of a segment sampled at rate_hz.
FixtureState EvaluateSegment(const FixtureSegment& segment, long long k, double rate_hz);

// Quintic smooth step s(u) and its derivative ds/du on [0, 1].
double SmoothStep(double u);
double SmoothStepDerivative(double u);

// Rotates v by the rotation vector r (Rodrigues): exp([r]x) v.
Eigen::Vector3d RotateVector(const Eigen::Vector3d& r, const Eigen::Vector3d& v);

}  // namespace chambercal
