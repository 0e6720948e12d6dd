// The checks of the settled runs before they become poses of a plateau:
// clipping found from the data and the pose-label check (IngestOptions).
#include <cmath>
#include <limits>

#include "core/text_util.h"
#include "ingest/ingest_internal.h"

namespace chambercal::ingest::internal {
namespace {

constexpr const char* kAxisNames[6] = {"ax", "ay", "az", "gx", "gy", "gz"};
constexpr double kInf = std::numeric_limits<double>::infinity();

// Output -> SI under the profile's nominal calibration, per axis:
// si = (out - zero) * scale.
struct NominalScale {
  std::array<Eigen::Vector3d, 2> zero{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  std::array<Eigen::Vector3d, 2> scale{Eigen::Vector3d::Ones(), Eigen::Vector3d::Ones()};
};

// Counts: through the profile's zero and sensitivity; other units through
// the unit (zero offset 0). False for a unit that is not known.
bool MakeNominalScale(const Resolved& r, NominalScale* n) {
  for (int s = 0; s < 2; ++s) {
    const SensorChannelProfile& c = r.profile->sensor[s];
    if (r.units[s] == "counts") {
      n->zero[s] = c.zero_counts;
      n->scale[s] = c.sensitivity.cwiseInverse();
    } else {
      const double f = SiToUnit(r.units[s], s == 0, r.gravity);
      if (!(f > 0)) return false;
      n->scale[s] = Eigen::Vector3d::Constant(1 / f);
    }
  }
  return true;
}

// A plan pose's input to each sensor [m/s^2, rad/s] and the allowed
// difference per axis without the noise term (IngestOptions::
// check_pose_labels).
struct PoseExpectation {
  std::array<Eigen::Vector3d, 2> input, tol;
};

PoseExpectation Expect(const IngestOptions& o, const Resolved& r, const Pose& p) {
  PoseExpectation e;
  const Eigen::Vector3d omega = p.rate_dps * (kPi / 180);
  e.input = {r.gravity * p.up, omega};
  const double mis = std::sin(o.pose_check_misalignment_deg * kPi / 180);
  for (int s = 0; s < 2; ++s) {
    const SensorChannelProfile& c = r.profile->sensor[s];
    const Eigen::Vector3d& u = e.input[s];
    e.tol[s] = o.pose_check_margin *
               (c.sensitivity_tolerance * u.cwiseAbs().array() + c.zero_offset_si + mis * u.norm())
                   .matrix();
  }
  e.tol[0].array() += omega.squaredNorm() * o.pose_check_lever_arm_m;
  return e;
}

// The run's means in SI and the standard deviations of the means.
struct SiMeans {
  std::array<Eigen::Vector3d, 2> mean, sigma;
};

SiMeans ToSi(const PoseStats& st, const NominalScale& n) {
  SiMeans m;
  const double nd = static_cast<double>(std::max<long long>(st.n_samples, 1));
  for (int s = 0; s < 2; ++s) {
    m.mean[s] = (st.mean[s] - n.zero[s]).cwiseProduct(n.scale[s]);
    m.sigma[s] =
        (st.cov[s].diagonal() / nd).cwiseMax(0).cwiseSqrt().cwiseProduct(n.scale[s].cwiseAbs());
  }
  return m;
}

// The sum over both sensors of (difference / tolerance)^2, and whether any
// axis is beyond its tolerance.
double Score(const IngestOptions& o, const PoseExpectation& e, const SiMeans& m, bool* off) {
  double score = 0;
  *off = false;
  for (int s = 0; s < 2; ++s) {
    for (int k = 0; k < 3; ++k) {
      const double tol = e.tol[s][k] + o.pose_check_sigmas * m.sigma[s][k];
      const double d = std::abs(m.mean[s][k] - e.input[s][k]);
      *off |= !(d <= tol);
      // (A zero tolerance, possible only for a profile without spreads at
      // zero input and noise, admits no difference.)
      score += tol > 0 ? (d / tol) * (d / tol) : (d > 0 ? kInf : 0);
    }
  }
  return score;
}

// The run's label against the plan: nullopt when it matches, else the plan
// pose nearest to its means.
std::optional<int> MislabelledAs(const IngestOptions& o, const ResolvedInputs& in,
                                 const NominalScale& n, const PoseStats& st) {
  const SiMeans m = ToSi(st, n);
  bool off = false, ignored = false;
  double best = kInf;
  int best_id = st.pose;
  for (const Pose& p : in.plan->poses) {
    const double score = Score(o, Expect(o, in.r, p), m, p.id == st.pose ? &off : &ignored);
    if (score < best) {
      best = score;
      best_id = p.id;
    }
  }
  if (!off) return std::nullopt;
  return best_id;
}

// Highest and lowest value of each axis over all runs.
struct LogRange {
  std::array<double, 6> hi, lo;
};

LogRange ObservedRange(const std::vector<RunRecord>& runs) {
  LogRange g;
  g.hi.fill(-kInf);
  g.lo.fill(kInf);
  for (const RunRecord& rec : runs) {
    if (!rec.extremes.any) continue;
    for (int i = 0; i < 6; ++i) {
      g.hi[i] = std::max(g.hi[i], rec.extremes.hi[i]);
      g.lo[i] = std::min(g.lo[i], rec.extremes.lo[i]);
    }
  }
  return g;
}

// The axes of `rec` clipped at the log's extremes (IngestOptions::
// detect_clipping); `min_run` consecutive samples make a stretch.
std::vector<ClippedAxis> ClippedAxes(const RunRecord& rec, const LogRange& g,
                                     const std::array<double, 6>& quantum, long long min_run) {
  std::vector<ClippedAxis> out;
  if (!rec.extremes.any) return out;
  const RunExtremes& x = rec.extremes;
  for (int i = 0; i < 6; ++i) {
    const double q = quantum[i];
    // An axis that holds one or two values over the whole log has no range
    // to be clipped at (a dead or constant channel).
    if (g.hi[i] - g.lo[i] <= q) continue;
    const double mean = rec.stats.mean[i / 3][i % 3], var = rec.stats.cov[i / 3](i % 3, i % 3);
    const bool collapsed = rec.stats.n_samples > 1 && var <= q * q / 4;
    if (x.hi[i] == g.hi[i] && (x.hi_best[i] >= min_run || (collapsed && g.hi[i] - mean <= q))) {
      out.push_back({kAxisNames[i], g.hi[i]});
    } else if (x.lo[i] == g.lo[i] &&
               (x.lo_best[i] >= min_run || (collapsed && mean - g.lo[i] <= q))) {
      out.push_back({kAxisNames[i], g.lo[i]});
    }
  }
  return out;
}

}  // namespace

void ResolveChecks(const IngestOptions& o, ResolvedInputs* in) {
  Resolved& r = in->r;
  NominalScale n;
  if (!o.check_pose_labels) {
    r.pose_check_state = "off (switched off)";
  } else if (!r.has_pose || r.detector) {
    r.pose_check_state = "off (no pose column: poses are matched by their up vector)";
  } else if (!in->plan) {
    r.pose_check_state = "off (no pose plan)";
  } else if (!r.profile) {
    r.pose_check_state = "off (no sensor profile: the nominal calibration is not known)";
    r.pose_check_unresolved = true;
  } else if (!MakeNominalScale(r, &n)) {
    r.pose_check_state = "off (an output unit is not known)";
    r.pose_check_unresolved = true;
  } else {
    r.pose_check = true;
    r.pose_check_state = "on";
  }
  r.clip_check = o.detect_clipping;
  r.clip_check_state = o.detect_clipping ? "on" : "off (switched off)";
  for (int s = 0; s < 2; ++s) {
    for (int k = 0; k < 3; ++k) {
      double q = 0;
      if (r.units[s] == "counts") {
        q = 1;
      } else if (r.profile) {
        const double f = SiToUnit(r.units[s], s == 0, r.gravity);
        if (f > 0) q = f / std::abs(r.profile->sensor[s].sensitivity[k]);
      }
      r.quantum[3 * s + k] = q;
    }
  }
}

std::vector<std::optional<ExcludedPose>> CheckRuns(const IngestOptions& o, const ResolvedInputs& in,
                                                   const std::vector<RunRecord>& runs) {
  std::vector<std::optional<ExcludedPose>> out(runs.size());
  const Resolved& r = in.r;
  if (!r.clip_check && !r.pose_check) return out;
  NominalScale n;
  if (r.pose_check) MakeNominalScale(r, &n);
  const LogRange g = ObservedRange(runs);
  const long long min_run =
      std::max(o.clip_min_samples, static_cast<long long>(std::ceil(o.clip_min_s * r.rate_hz)));
  for (size_t i = 0; i < runs.size(); ++i) {
    const PoseStats& st = runs[i].stats;
    ExcludedPose e;
    e.pose = st.pose;
    e.n_samples = st.n_samples;
    e.t_start_s = st.t_start_s;
    e.t_end_s = st.t_end_s;
    if (r.clip_check) e.clipped = ClippedAxes(runs[i], g, r.quantum, min_run);
    if (!e.clipped.empty()) {
      e.reason = PoseExclusion::kClipped;
      out[i] = std::move(e);
      continue;
    }
    if (!r.pose_check || st.pose < 0) continue;
    if (const std::optional<int> as = MislabelledAs(o, in, n, st)) {
      e.reason = PoseExclusion::kPoseLabel;
      e.best_match = *as;
      out[i] = std::move(e);
    }
  }
  return out;
}

}  // namespace chambercal::ingest::internal
