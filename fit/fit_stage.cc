#include "fit/fit_stage.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "core/error.h"
#include "core/gravity.h"
#include "fit/fit_util.h"
#include "fit/known_rotation.h"

namespace chambercal {
namespace {

bool IsTest(const FitStageOptions& options, int id) {
  switch (options.split) {
    case FitStageOptions::Split::kEvenOdd:
      return id % 2 != 0;
    case FitStageOptions::Split::kAll:
      return false;
    case FitStageOptions::Split::kExplicit:
      return std::find(options.test_poses.begin(), options.test_poses.end(), id) !=
             options.test_poses.end();
  }
  return false;
}

std::string PlateauText(const Plateau& p) {
  std::ostringstream s;
  s << "plateau " << p.index;
  if (p.temp_known) s << " (" << p.temp_c << " degC)";
  return s.str();
}

// The lever arm in the summary: each estimate (mm, with sigma) as a note,
// exclusions as a warning.
void RecordLeverArm(const LeverArmFit& l, const Plateau& plateau, FitStageSummary* sum) {
  if (l.use == LeverArmUse::kEstimated) {
    ++sum->lever_arm_estimates;
    sum->notes.push_back(PlateauText(plateau) + " accel: " + LeverArmText(l.r_m, l.covariance));
  } else if (l.use == LeverArmUse::kExcluded) {
    sum->lever_arm_excluded_poses += l.spinning_poses;
    sum->warnings.push_back(PlateauText(plateau) + " accel: " + std::to_string(l.spinning_poses) +
                            " spinning poses left out (their spins do not determine the lever "
                            "arm; --lever-arm)");
  }
}

// The gyroscope's g-sensitivity in the summary: each estimate (input-
// referred, deg/s/g) as a note, and a note when the poses do not determine it.
void RecordGSensitivity(const SensorFit& fit, const Plateau& plateau, FitStageSummary* sum) {
  const GSensitivityFit& g = fit.g_sensitivity;
  if (g.use == GSensitivityUse::kEstimated) {
    ++sum->g_sensitivity_estimates;
    sum->notes.push_back(
        PlateauText(plateau) +
        " gyro: " + GSensitivityText(g.k_g, g.covariance, SensorParams::FromVector(fit.params)));
  } else if (g.use == GSensitivityUse::kNotDetermined) {
    sum->notes.push_back(PlateauText(plateau) +
                         " gyro: g-sensitivity not estimated (K_g = 0): the static training poses' "
                         "up vectors do not span 3-D (at least 4 not in one plane are needed)");
  }
}

// A significant second-order scale term in the summary: a warning naming
// the axes, each in % of the range its poses cover, with sigma and z.
void RecordNonlinearity(const SensorFit& fit, Sensor sensor, const Plateau& plateau,
                        FitStageSummary* sum) {
  if (!fit.nonlinearity || !fit.nonlinearity->AnySignificant()) return;
  ++sum->nonlinear_fits;
  std::string axes;
  constexpr const char* kAxis[] = {"x", "y", "z"};
  for (int i = 0; i < 3; ++i) {
    const AxisNonlinearity& a = fit.nonlinearity->axis[i];
    if (!a.significant) continue;
    char buf[128];
    std::snprintf(buf, sizeof(buf), "%s %.3g %% of range (sigma %.2g, z %.1f)", kAxis[i], a.pct,
                  a.pct_std, a.z);
    axes += (axes.empty() ? "" : ", ") + std::string(buf);
  }
  sum->warnings.push_back(PlateauText(plateau) + " " + SensorName(sensor) +
                          ": significant nonlinearity (second-order scale term; the delivered "
                          "model is linear): " + axes);
}

void Record(const SensorFit& fit, Sensor sensor, const Plateau& plateau, int derivative_errors,
            FitStageSummary* sum) {
  ++sum->fits;
  sum->total_iterations += fit.iterations;
  sum->derivative_check_errors += std::max(0, derivative_errors);
  for (const PoseResidual& r : fit.residuals) sum->outlier_poses += r.outlier ? 1 : 0;
  if (fit.status == kStatusNotDetermined) {
    ++sum->not_determined;
    sum->warnings.push_back(PlateauText(plateau) + " " + SensorName(sensor) +
                            ": not determined, " + fit.reason);
  } else if (!fit.converged) {
    ++sum->not_converged;
    sum->warnings.push_back(PlateauText(plateau) + " " + SensorName(sensor) + ": solver " +
                            fit.status);
  }
  if (fit.status == kStatusInconsistent) {
    ++sum->inconsistent;
    sum->warnings.push_back(PlateauText(plateau) + " " + SensorName(sensor) +
                            ": inconsistent fit, " + ConsistencyText(fit));
  }
  RecordLeverArm(fit.lever_arm, plateau, sum);
  RecordGSensitivity(fit, plateau, sum);
  RecordNonlinearity(fit, sensor, plateau, sum);
  if (!fit.outliers.empty()) {
    sum->warnings.push_back(PlateauText(plateau) + " " + SensorName(sensor) + ": outlier poses " +
                            fit_internal::IdList(fit.outliers));
  }
  if (derivative_errors != 0) {
    sum->warnings.push_back(PlateauText(plateau) + " " + SensorName(sensor) +
                            ": derivative check found " + std::to_string(derivative_errors) +
                            " mismatching Jacobian entries");
  }
}

// The fit of a sensor the poses cannot determine (`e`: the estimator's
// kNumerical error naming the parameters and the poses to add).
SensorFit NotDetermined(const Error& e) {
  SensorFit f;
  f.status = kStatusNotDetermined;
  f.converged = false;
  f.reason = e.message() + (e.hint().empty() ? "" : " (" + e.hint() + ")");
  return f;
}

}  // namespace

constexpr double kRadPerDeg = 3.14159265358979323846 / 180.0;

Eigen::Vector3d TrueInput(Sensor sensor, const Pose& pose, double gravity_mps2) {
  return sensor == Sensor::kAccel ? Eigen::Vector3d(gravity_mps2 * pose.up)
                                  : Eigen::Vector3d(kRadPerDeg * pose.rate_dps);
}

Eigen::Matrix3d LeverArmJacobianOf(const Pose& pose) {
  return LeverArmJacobian(kRadPerDeg * pose.rate_dps);
}

Eigen::Matrix3d NoiseSampleCovariance(const Eigen::Vector3d& density_si, const Eigen::Vector3d& k,
                                      double rate_hz, double quantization_step) {
  const Eigen::Vector3d sigma = density_si.cwiseProduct(k.cwiseAbs()) * std::sqrt(rate_hz);
  const Eigen::Vector3d var =
      sigma.cwiseAbs2() + Eigen::Vector3d::Constant(quantization_step * quantization_step / 12.0);
  return var.asDiagonal();
}

void SetFromProfile(const SensorProfile& profile, const std::array<double, 2>& unit_per_si,
                    double rate_hz, double bias_bound_factor, FitStageOptions* options) {
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const SensorChannelProfile& ch = profile.Channel(s);
    SensorParams nominal;
    if (unit_per_si[si] > 0) {
      nominal.k = Eigen::Vector3d::Constant(unit_per_si[si]);
    } else {
      nominal = ch.Nominal();
    }
    options->nominal[si] = nominal;
    if (ch.noise_density_si > 0 && rate_hz > 0) {
      options->noise_sample_cov[si] =
          NoiseSampleCovariance(Eigen::Vector3d::Constant(ch.noise_density_si), nominal.k, rate_hz,
                                unit_per_si[si] > 0 ? 0.0 : 1.0);
    }
    options->bias_bound_si[si] = bias_bound_factor * ch.zero_offset_si;
    // A log in SI units resolves one LSB of the part (in output units).
    const double max_sensitivity = ch.sensitivity.cwiseAbs().maxCoeff();
    if (unit_per_si[si] > 0 && max_sensitivity > 0) {
      options->variance_floor[si] = std::pow(unit_per_si[si] / max_sensitivity, 2) / 12;
    }
  }
}

const char* FitModeName(FitStageOptions::Mode mode) {
  switch (mode) {
    case FitStageOptions::Mode::kKnownOrientation:
      return "known_orientation";
    case FitStageOptions::Mode::kReferenceFree:
      return "reference_free";
  }
  return "known_orientation";
}

std::string FitStageSummary::BriefReport() const {
  std::ostringstream s;
  s << "fit (" << FitModeName(mode) << "): " << plateaus << " plateaus, " << fits
    << " sensor fits, " << not_converged << " not converged, ";
  if (not_determined > 0) s << not_determined << " not determined, ";
  if (inconsistent > 0) s << inconsistent << " inconsistent, ";
  s << outlier_poses << " outlier residuals, "
    << total_iterations << " Ipopt iterations, " << seconds << " s";
  if (lever_arm_estimates > 0) s << ", lever arm estimated in " << lever_arm_estimates << " plateaus";
  if (lever_arm_excluded_poses > 0) {
    s << ", " << lever_arm_excluded_poses << " spinning accelerometer poses left out";
  }
  if (g_sensitivity_estimates > 0) {
    s << ", gyro g-sensitivity estimated in " << g_sensitivity_estimates << " plateaus";
  }
  if (nonlinear_fits > 0) s << ", significant nonlinearity in " << nonlinear_fits << " fits";
  for (const auto& n : notes) s << "\n  note: " << n;
  for (const auto& w : warnings) s << "\n  warning: " << w;
  return s.str();
}

// The variance floor of sensor si for a log in `unit`.
double VarianceFloor(const FitStageOptions& options, int si, const std::string& unit) {
  if (options.variance_floor[si] >= 0) return options.variance_floor[si];
  return unit == "counts" ? 1.0 / 12 : 0.0;
}

ReferenceFreeData ReferenceFreeDataOf(const FitStageOptions& options, const Plateau& plateau,
                                      double gravity_mps2, const std::array<std::string, 2>& units) {
  ReferenceFreeData data;
  data.gravity_mps2 = gravity_mps2;
  for (int si = 0; si < 2; ++si) data.variance_floor[si] = VarianceFloor(options, si, units[si]);
  for (size_t k = 0; k < plateau.poses.size(); ++k) {
    const PoseStats& ps = plateau.poses[k];
    StaticObservation s;
    s.id = FitPoseId(ps, k);
    s.train = !IsTest(options, s.id);
    s.n_samples = ps.n_samples;
    s.mean = ps.mean;
    s.sample_cov = ps.cov;
    data.statics.push_back(s);
  }
  for (size_t m = 0; m < plateau.motion.size(); ++m) {
    const MotionSegment& seg = plateau.motion[m];
    if (seg.from < 0 || seg.to < 0 || seg.from >= static_cast<int>(plateau.poses.size()) ||
        seg.to >= static_cast<int>(plateau.poses.size())) {
      throw Error(ErrorKind::kInput,
                  PlateauText(plateau) + ": motion segment " + std::to_string(m) +
                      " refers to poses " + std::to_string(seg.from) + " -> " +
                      std::to_string(seg.to) + ", which do not exist",
                  "re-run ingest");
    }
    std::vector<Eigen::Vector3d> y(seg.t_s.size());
    for (size_t j = 0; j < y.size(); ++j) y[j] = {seg.gyro[0][j], seg.gyro[1][j], seg.gyro[2][j]};
    MotionObservation mo;
    mo.from = seg.from;
    mo.to = seg.to;
    mo.train = data.statics[static_cast<size_t>(seg.to)].train;
    mo.intervals = MakeRateIntervals(seg.t_s, y);
    data.motions.push_back(std::move(mo));
  }
  return data;
}

FitArtifact FitPlateaus(const FitStageOptions& options, const PlateausArtifact& in,
                        FitStageSummary* summary) {
  const auto t0 = std::chrono::steady_clock::now();
  FitStageSummary local;
  FitStageSummary& sum = summary ? *summary : local;
  sum = FitStageSummary{};
  const bool reference_free = options.mode == FitStageOptions::Mode::kReferenceFree;
  sum.mode = options.mode;

  const double g = options.gravity_mps2 > 0 ? options.gravity_mps2 : in.gravity_mps2;
  if (!IsEarthGravity(g)) {
    throw Error(ErrorKind::kUsage, "local gravity " + std::to_string(g) + " m/s^2 is implausible",
                "pass --gravity or --latitude-deg/--height-m to ingest or fit");
  }
  if (in.plateaus.empty()) {
    throw Error(ErrorKind::kInput, "no temperature plateaus with settled poses",
                "check the ingest summary",
                {in.summary.files.empty() ? std::string() : in.summary.files.front(), 0, 0});
  }

  FitArtifact out;
  out.unit_id = in.unit_id;
  out.mode = FitModeName(options.mode);
  out.units = in.units;
  out.gravity_mps2 = g;
  for (const Plateau& plateau : in.plateaus) {
    PlateauFit pf;
    pf.plateau = plateau.index;
    pf.temp_c = plateau.temp_c;
    pf.direction = plateau.direction;
    // The plateau in the message, except for I/O errors (the solver module
    // that cannot be loaded), which are not about the plateau.
    auto with_context = [&](const Error& e) {
      if (e.kind() == ErrorKind::kIo) return e;
      return Error(e.kind(), PlateauText(plateau) + ": " + e.message(), e.hint(), e.where());
    };
    if (reference_free) {
      if (plateau.motion.empty()) {
        throw Error(ErrorKind::kInput,
                    PlateauText(plateau) +
                        " has no motion segments: the reference-free gyroscope fit integrates the "
                        "gyroscope between static intervals",
                    "run ingest with static-interval detection (--detect-static) so that it keeps "
                    "the motion between static intervals, or use --mode known (--mode offsets "
                    "for a log held still through a temperature ramp)");
      }
      ReferenceFreeResult r;
      try {
        ReferenceFreeOptions rf = options.reference_free;
        for (int si = 0; si < 2; ++si) {
          if (options.bias_bound_si[si] > 0) rf.bias_bound_si[si] = options.bias_bound_si[si];
        }
        r = FitReferenceFree(options.estimator, rf, ReferenceFreeDataOf(options, plateau, g, in.units),
                             options.nominal, options.noise_sample_cov);
      } catch (const Error& e) {
        if (e.kind() != ErrorKind::kNumerical) throw with_context(e);
        // The reference-free sensors are fitted together (the gyroscope
        // in the accelerometer's gauge): neither is determined.
        for (SensorFit& f : r.fit) f = NotDetermined(e);
      }
      for (Sensor sensor : kSensors) {
        const int si = static_cast<int>(sensor);
        pf.sensor[si] = std::move(r.fit[si]);
        Record(pf.sensor[si], sensor, plateau, r.solver[si].derivative_check_errors, &sum);
      }
    } else {
      // The accelerometer's lever arm (when it estimated one) puts the
      // centripetal term into the specific force the gyroscope sees.
      Eigen::Vector3d lever_arm_m = Eigen::Vector3d::Zero();
      for (Sensor sensor : kSensors) {
        const int si = static_cast<int>(sensor);
        std::vector<PoseObservation> obs;
        for (const PoseStats& ps : plateau.poses) {
          const int idx = in.plan.Find(ps.pose);
          if (idx < 0) {
            throw Error(ErrorKind::kInput,
                        PlateauText(plateau) + " has pose id " + std::to_string(ps.pose) +
                            ", which is not in the pose plan",
                        ps.pose < 0 ? "poses without a plan id need --mode reference-free"
                                    : "re-run ingest with the plan the fixture used");
          }
          PoseObservation o;
          o.pose = ps.pose;
          o.s_true_si = TrueInput(sensor, in.plan.poses[idx], g);
          if (sensor == Sensor::kAccel) o.lever = LeverArmJacobianOf(in.plan.poses[idx]);
          if (sensor == Sensor::kGyro) {
            o.force_si = TrueInput(Sensor::kAccel, in.plan.poses[idx], g) +
                         LeverArmJacobianOf(in.plan.poses[idx]) * lever_arm_m;
          }
          o.mean = ps.mean[si];
          o.sample_cov = ps.cov[si];
          o.n_samples = ps.n_samples;
          o.train = !IsTest(options, ps.pose);
          obs.push_back(o);
        }
        // Known-angle turns of the plan (fit/known_rotation.h), after the poses.
        const size_t first_turn = obs.size();
        if (sensor == Sensor::kGyro) AppendKnownRotations(in.plan, plateau, g, &obs);
        for (size_t k = first_turn; k < obs.size(); ++k) {
          obs[k].train = !IsTest(options, obs[k].pose);
        }
        StaticFitOptions est = options.estimator;
        if (options.bias_bound_si[si] > 0) est.bias_bound_si = options.bias_bound_si[si];
        est.variance_floor = VarianceFloor(options, si, in.units[si]);
        StaticFitResult r;
        try {
          r = FitStaticSensor(est, sensor, obs, options.nominal[si], options.noise_sample_cov[si]);
        } catch (const Error& e) {
          if (e.kind() != ErrorKind::kNumerical) throw with_context(e);
          pf.sensor[si] = NotDetermined(e);
          Record(pf.sensor[si], sensor, plateau, 0, &sum);
          continue;
        }
        pf.sensor[si] = std::move(r.fit);
        if (pf.sensor[si].lever_arm.use == LeverArmUse::kEstimated) {
          lever_arm_m = pf.sensor[si].lever_arm.r_m;
        }
        for (size_t k = first_turn; k < pf.sensor[si].residuals.size(); ++k) {
          pf.sensor[si].residuals[k].kind = "rotation";
        }
        CheckConsistency(options.consistency, est, r.poses, &pf.sensor[si]);
        if (options.check_nonlinearity) {
          pf.sensor[si].nonlinearity =
              CheckNonlinearity(options.nonlinearity, est, r.poses, pf.sensor[si]);
        }
        Record(pf.sensor[si], sensor, plateau, r.solver.derivative_check_errors, &sum);
      }
    }
    out.plateaus.push_back(std::move(pf));
    ++sum.plateaus;
  }
  if (sum.not_determined == sum.fits) {
    throw Error(ErrorKind::kNumerical,
                "no sensor of any plateau is determined by its poses: " +
                    out.plateaus.front().sensor[0].reason,
                "see the plan's poses and the fit mode (a log held still in one orientation "
                "through a temperature ramp: --mode offsets)");
  }
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace chambercal
