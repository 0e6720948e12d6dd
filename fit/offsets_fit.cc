#include "fit/offsets_fit.h"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "core/error.h"
#include "core/text_util.h"

namespace chambercal {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Sample-weighted mean output of a plateau's runs and the covariance of that
// mean (pooled sample covariance / samples), per sensor.
struct PlateauMean {
  std::array<Eigen::Vector3d, 2> mean{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  std::array<Eigen::Matrix3d, 2> cov_of_mean{Eigen::Matrix3d::Zero(), Eigen::Matrix3d::Zero()};
  long long n = 0;
};

PlateauMean PoolRuns(const Plateau& p) {
  PlateauMean m;
  for (const PoseStats& r : p.poses) m.n += r.n_samples;
  if (m.n <= 1) {
    throw Error(ErrorKind::kInput,
                "plateau " + std::to_string(p.index) + " has " + std::to_string(m.n) +
                    " samples in its pose runs",
                "re-run ingest (--ramp-bin-c, --ramp-split-runs) on the ramp log");
  }
  const double n = static_cast<double>(m.n);
  for (int s = 0; s < 2; ++s) {
    for (const PoseStats& r : p.poses) {
      const double w = static_cast<double>(r.n_samples) / n;
      m.mean[s] += w * r.mean[s];
      m.cov_of_mean[s] += w * r.cov[s];
    }
    m.cov_of_mean[s] /= n;
  }
  return m;
}

SensorParams ReferenceAt(const OffsetsFitOptions& o, Sensor s, double temp_c) {
  return o.base ? o.base->Evaluate(s, temp_c) : *o.nominal[static_cast<int>(s)];
}

// Throws unless the reference exists and is in the plateaus' units.
void CheckReference(const OffsetsFitOptions& o, const PlateausArtifact& plateaus) {
  if (o.base) {
    for (Sensor s : kSensors) {
      const int si = static_cast<int>(s);
      if (o.base->units[si] != plateaus.units[si]) {
        throw Error(ErrorKind::kUsage,
                    std::string("the base model's ") + SensorName(s) + " unit is '" +
                        o.base->units[si] + "', the log's is '" + plateaus.units[si] + "'",
                    "pass a base model calibrated in the same units, or re-run ingest with "
                    "--accel-unit / --gyro-unit");
      }
    }
    return;
  }
  if (!o.nominal[0] || !o.nominal[1]) {
    throw Error(ErrorKind::kUsage,
                "the offsets mode needs reference scales and misalignments: no base model and "
                "no sensor profile",
                "pass --base-model model.json (an earlier full calibration) or --profile");
  }
}

// The input direction the reference reads from a mean output at temp_c.
Eigen::Vector3d Direction(const OffsetsFitOptions& o, const Eigen::Vector3d& mean, double temp_c) {
  const SensorParams ref = ReferenceAt(o, Sensor::kAccel, temp_c);
  return (ref.M().inverse() * (mean - ref.b)).normalized();
}

// Throws for a rate-table pose, or a pose run whose accelerometer direction
// is more than the allowed angle from `u` (another orientation).
void CheckStill(const OffsetsFitOptions& o, const PlateausArtifact& plateaus,
                const Eigen::Vector3d& u) {
  for (const Plateau& p : plateaus.plateaus) {
    for (const PoseStats& r : p.poses) {
      const int k = r.pose >= 0 ? plateaus.plan.Find(r.pose) : -1;
      const std::string where = "plateau " + std::to_string(p.index) + " pose run at t " +
                                FormatDouble(r.t_start_s) + "-" + FormatDouble(r.t_end_s) + " s";
      if (k >= 0 && !plateaus.plan.poses[static_cast<size_t>(k)].IsStatic()) {
        throw Error(ErrorKind::kInput, where + " is rate-table pose " + std::to_string(r.pose),
                    "the offsets mode takes a log held still; use `fit --mode known` for a "
                    "tumble and rate-table sweep");
      }
      const double c = std::clamp(Direction(o, r.mean[0], r.temp_c).dot(u), -1.0, 1.0);
      const double deg = std::acos(c) * 180 / kPi;
      if (deg > o.max_orientation_change_deg) {
        throw Error(ErrorKind::kInput,
                    where + " is " + FormatDouble(deg) +
                        " deg from the log's mean orientation (at most " +
                        FormatDouble(o.max_orientation_change_deg) + ")",
                    "the offsets mode takes one still orientation; use `fit --mode known` "
                    "for several poses");
      }
    }
  }
}

SensorFit HeldFit(const SensorParams& ref, const Eigen::Vector3d& b, const Eigen::Matrix3d& cov,
                  const char* gauge, const char* unit) {
  SensorFit f;
  f.status = "converged";
  f.converged = true;
  SensorParams p = ref;
  p.b = b;
  f.params = p.ToVector();
  f.covariance.block<3, 3>(kBx, kBx) = cov;
  f.crb = f.covariance;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      const double d = std::sqrt(cov(i, i) * cov(j, j));
      f.correlation(kBx + i, kBx + j) = d > 0 ? cov(i, j) / d : 0;
    }
    f.std_over_crb[kBx + i] = 1;
  }
  f.gauge = gauge;
  for (int i = 0; i < kNumParams; ++i) {
    if (i < kBx || i > kBz) f.fixed_params.push_back(ParamNames()[static_cast<size_t>(i)]);
  }
  f.crb_noise = "pooled";
  f.residual_unit = unit;
  return f;
}

}  // namespace

std::string OffsetsFitSummary::BriefReport() const {
  char range[96], earth[32];
  std::snprintf(range, sizeof range, "%.1f .. %.1f degC", temp_min_c, temp_max_c);
  std::snprintf(earth, sizeof earth, "%.3g", earth_rate_bound.maxCoeff());
  std::string s = "fit (offsets): " + std::to_string(plateaus) + " temperature bins, " +
                  std::to_string(pose_runs) + " pose runs, " + range + "; k and alpha held at " +
                  reference + "; gyro offsets absolute (Earth's rate leaves at most " + earth +
                  " " + gyro_unit +
                  " in them), accel offsets: drift only, level from the reference";
  for (const std::string& n : notes) s += "\n  note: " + n;
  return s;
}

FitArtifact FitOffsets(const OffsetsFitOptions& o, const PlateausArtifact& plateaus,
                       OffsetsFitSummary* summary) {
  OffsetsFitSummary local;
  OffsetsFitSummary& sum = summary ? *summary : local;
  sum = OffsetsFitSummary{};
  CheckReference(o, plateaus);
  if (plateaus.plateaus.empty()) {
    throw Error(ErrorKind::kInput, "plateaus.json has no plateaus", "re-run ingest");
  }
  const double g = o.gravity_mps2 > 0 ? o.gravity_mps2 : plateaus.gravity_mps2;
  std::vector<PlateauMean> means;
  long long n_all = 0;
  double t_bar = 0;
  Eigen::Vector3d y_bar = Eigen::Vector3d::Zero(), b_ref_bar = Eigen::Vector3d::Zero();
  for (const Plateau& p : plateaus.plateaus) {
    means.push_back(PoolRuns(p));
    n_all += means.back().n;
  }
  for (size_t i = 0; i < means.size(); ++i) {
    const Plateau& p = plateaus.plateaus[i];
    const double w = static_cast<double>(means[i].n) / static_cast<double>(n_all);
    t_bar += w * p.temp_c;
    y_bar += w * means[i].mean[0];
    b_ref_bar += w * ReferenceAt(o, Sensor::kAccel, p.temp_c).b;
  }
  // The specific force, g along the direction the reference reads on
  // average, and the level c that gives the offsets the reference's mean.
  const SensorParams ref_bar = ReferenceAt(o, Sensor::kAccel, t_bar);
  const Eigen::Vector3d u = (ref_bar.M().inverse() * (y_bar - b_ref_bar)).normalized();
  CheckStill(o, plateaus, u);
  const Eigen::Vector3d f = g * u;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < means.size(); ++i) {
    const double temp = plateaus.plateaus[i].temp_c;
    const SensorParams ref = ReferenceAt(o, Sensor::kAccel, temp);
    c += (static_cast<double>(means[i].n) / static_cast<double>(n_all)) *
         (ref.b - means[i].mean[0] + ref.M() * f);
  }

  const char* gauge = o.base ? kOffsetsGaugeBase : kOffsetsGaugeNominal;
  FitArtifact out;
  out.unit_id = plateaus.unit_id;
  out.mode = kOffsetsFitMode;
  out.units = plateaus.units;
  out.gravity_mps2 = g;
  sum.temp_min_c = sum.temp_max_c = plateaus.plateaus[0].temp_c;
  for (size_t i = 0; i < means.size(); ++i) {
    const Plateau& p = plateaus.plateaus[i];
    PlateauFit pf;
    pf.plateau = p.index;
    pf.temp_c = p.temp_c;
    pf.direction = p.direction;
    const SensorParams ra = ReferenceAt(o, Sensor::kAccel, p.temp_c);
    const SensorParams rg = ReferenceAt(o, Sensor::kGyro, p.temp_c);
    pf.sensor[0] =
        HeldFit(ra, means[i].mean[0] - ra.M() * f + c, means[i].cov_of_mean[0], gauge, "mg");
    pf.sensor[1] = HeldFit(rg, means[i].mean[1], means[i].cov_of_mean[1], gauge, "deg/s");
    out.plateaus.push_back(std::move(pf));
    sum.pose_runs += static_cast<int>(p.poses.size());
    sum.temp_min_c = std::min(sum.temp_min_c, p.temp_c);
    sum.temp_max_c = std::max(sum.temp_max_c, p.temp_c);
  }
  sum.plateaus = static_cast<int>(out.plateaus.size());
  sum.reference = o.base ? "the base model (unit " + o.base->unit_id + ")"
                         : std::string("nominal (not calibrated)");
  sum.gyro_unit = plateaus.units[1];
  const Eigen::Matrix3d m_gyro = ReferenceAt(o, Sensor::kGyro, t_bar).M();
  for (int a = 0; a < 3; ++a) sum.earth_rate_bound[a] = m_gyro.row(a).norm() * kEarthRateRadps;
  if (sum.plateaus == 1) {
    sum.notes.push_back(
        "one temperature bin: a temperature model needs several; ingest the ramp with "
        "--ramp-bin-c W --ramp-split-runs");
  }
  if (!o.base) {
    sum.notes.push_back(
        "no base model: the accelerometer's offset drift includes its scale's drift times the "
        "1 g input (one orientation cannot separate them); scales and misalignments are "
        "nominal, not calibrated");
  }
  return out;
}

}  // namespace chambercal
