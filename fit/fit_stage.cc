#include "fit/fit_stage.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>

#include "core/error.h"

namespace chambercal {

Eigen::Vector3d TrueInput(Sensor sensor, const Pose& pose, double gravity_mps2) {
  constexpr double kRadPerDeg = 3.14159265358979323846 / 180.0;
  return sensor == Sensor::kAccel ? Eigen::Vector3d(gravity_mps2 * pose.up)
                                  : Eigen::Vector3d(kRadPerDeg * pose.rate_dps);
}

std::string FitStageSummary::BriefReport() const {
  std::ostringstream s;
  s << "fit: " << plateaus << " plateaus, " << fits << " sensor fits, " << not_converged
    << " not converged, " << total_iterations << " Ipopt iterations, " << seconds << " s";
  for (const auto& w : warnings) s << "\n  warning: " << w;
  return s.str();
}

FitArtifact FitPlateaus(const FitStageOptions& options, const PlateausArtifact& in,
                        FitStageSummary* summary) {
  const auto t0 = std::chrono::steady_clock::now();
  FitStageSummary local;
  FitStageSummary& sum = summary ? *summary : local;
  sum = FitStageSummary{};

  const double g = options.gravity_mps2 > 0 ? options.gravity_mps2 : in.gravity_mps2;
  if (!(g > 9 && g < 10.5)) {
    throw Error(ErrorKind::kUsage, "local gravity " + std::to_string(g) + " m/s^2 is implausible",
                "pass --gravity or --latitude-deg/--height-m to ingest or fit");
  }
  if (in.plateaus.empty()) {
    throw Error(ErrorKind::kInput, "no temperature plateaus with settled poses", "check the ingest summary",
                {in.summary.files.empty() ? std::string() : in.summary.files.front(), 0, 0});
  }
  auto is_test = [&](int id) {
    switch (options.split) {
      case FitStageOptions::Split::kEvenOdd: return id % 2 == 1;
      case FitStageOptions::Split::kAll: return false;
      case FitStageOptions::Split::kExplicit:
        return std::find(options.test_poses.begin(), options.test_poses.end(), id) !=
               options.test_poses.end();
    }
    return false;
  };

  FitArtifact out;
  out.unit_id = in.unit_id;
  out.units = in.units;
  out.gravity_mps2 = g;
  for (const Plateau& plateau : in.plateaus) {
    PlateauFit pf;
    pf.plateau = plateau.index;
    pf.temp_c = plateau.temp_c;
    pf.direction = plateau.direction;
    for (Sensor sensor : kSensors) {
      const int si = static_cast<int>(sensor);
      std::vector<PoseObservation> obs;
      for (const PoseStats& ps : plateau.poses) {
        const int idx = in.plan.Find(ps.pose);
        if (idx < 0) {
          throw Error(ErrorKind::kInput,
                      "plateau " + std::to_string(plateau.index) + " has pose id " +
                          std::to_string(ps.pose) + ", which is not in the pose plan",
                      "re-run ingest with the plan the fixture used");
        }
        PoseObservation o;
        o.pose = ps.pose;
        o.s_true_si = TrueInput(sensor, in.plan.poses[idx], g);
        o.mean = ps.mean[si];
        o.sample_cov = ps.cov[si];
        o.n_samples = ps.n_samples;
        o.train = !is_test(ps.pose);
        obs.push_back(o);
      }
      StaticFitResult r;
      try {
        r = FitStaticSensor(options.estimator, sensor, obs, options.nominal[si],
                            options.noise_sample_cov[si]);
      } catch (const Error& e) {
        throw Error(e.kind(),
                    "plateau " + std::to_string(plateau.index) + " (" +
                        std::to_string(plateau.temp_c) + " degC): " + e.message(),
                    e.hint(), e.where());
      }
      pf.sensor[si] = std::move(r.fit);
      ++sum.fits;
      sum.total_iterations += r.solver.iterations;
      if (!pf.sensor[si].converged) {
        ++sum.not_converged;
        sum.warnings.push_back("plateau " + std::to_string(plateau.index) + " " +
                               SensorName(sensor) + ": solver " + r.solver.Status());
      }
    }
    out.plateaus.push_back(std::move(pf));
    ++sum.plateaus;
  }
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace chambercal
