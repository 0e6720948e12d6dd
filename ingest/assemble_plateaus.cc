// The step of Ingest after the passes: settled runs + temperature trace ->
// plateaus (segmentation.h), each with its poses, noise interval and motion.
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"
#include "core/text_util.h"
#include "ingest/ingest_internal.h"

namespace chambercal::ingest::internal {
namespace {

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Says where the rows went: "every row has pose -1" is wrong when they were
// rejected (saturated, temperature glitches, short runs after time gaps).
[[noreturn]] void ThrowNoRuns(const std::string& log, const Resolved& r,
                              const std::array<long long, kNumReasons>& rejected) {
  std::string why;
  for (int k = 0; k < kNumReasons; ++k) {
    if (rejected[k] > 0) {
      why += (why.empty() ? "; rows rejected: " : ", ") + std::string(ReasonName(k)) + " " +
             std::to_string(rejected[k]);
    }
  }
  ThrowInput({log, 0, 0},
             r.detector ? "no static interval found in the log" + why
                        : "no settled pose run in the log (every row has pose -1, or the runs "
                          "are too short)" +
                              why,
             r.detector ? "check the log (it must hold still between moves), or set the "
                          "detector threshold (--static-threshold-factor, --static-min-s)"
                        : "check the pose column: the id of the plan pose while settled, -1 "
                          "while moving");
}

// Every run inside a plateau was left out by the checks (CheckRuns; `ex`
// not empty).
[[noreturn]] void ThrowAllExcluded(const std::string& log, const std::vector<ExcludedPose>& ex) {
  ThrowInput({log, 0, 0},
             "every settled pose run was left out (" + std::to_string(ex.size()) +
                 "; the first: " + ExcludedPoseText(ex[0]) + ")",
             "check the pose plan and the sensor profile, or switch the checks off "
             "(--no-pose-check, --no-clip-detect)");
}

// One span over the whole log.
std::vector<PlateauSpan> WholeLog(const PassResults& res) {
  PlateauSpan s;
  s.t_start_s = res.first_t;
  s.t_end_s = res.last_t;
  return {s};
}

// The stable spans of the trace (the whole log when it is isothermal) and
// the span of each run (-1: outside every span).
std::vector<PlateauSpan> StableSpans(const IngestOptions& o, const std::string& log,
                                     const PassResults& res, std::vector<int>* run_plateau) {
  std::vector<PlateauSpan> spans = FindPlateaus(res.trace, o.plateau);
  double tmin = std::numeric_limits<double>::infinity(), tmax = -tmin;
  for (const auto& b : res.trace.bins()) {
    tmin = std::min(tmin, b.temp_min);
    tmax = std::max(tmax, b.temp_max);
  }
  // Isothermal log (e.g. shorter than a plateau): the whole log is one.
  if (tmax - tmin < o.plateau.merge_tolerance_c) spans = WholeLog(res);
  if (spans.empty()) {
    ThrowInput({log, 0, 0},
               "no temperature plateau found: |dT/dt| never stays below " +
                   FormatDouble(o.plateau.max_rate_c_per_min) + " deg C/min for " +
                   FormatDouble(o.plateau.min_duration_s) + " s (temperature " + Fixed(tmin, 2) +
                   " .. " + Fixed(tmax, 2) + " deg C)",
               "raise --plateau-max-rate, lower --plateau-min-s, or use --ramp-bin-c for a "
               "continuous ramp");
  }
  const std::vector<RunRecord>& runs = res.runs;
  for (size_t i = 0; i < runs.size(); ++i) {
    (*run_plateau)[i] = FindSpan(spans, 0.5 * (runs[i].stats.t_start_s + runs[i].stats.t_end_s));
  }
  return spans;
}

// Unit up vector of an accelerometer mean (counts through the profile), or
// nullopt when it cannot be told.
std::optional<Eigen::Vector3d> UpFromAccel(const Eigen::Vector3d& mean, const Resolved& r) {
  Eigen::Vector3d a = mean;
  if (r.units[0] == "counts") {
    if (!r.profile) return std::nullopt;
    const SensorChannelProfile& c = r.profile->sensor[0];
    a = (mean - c.zero_counts).cwiseQuotient(c.sensitivity);
  }
  if (a.norm() == 0) return std::nullopt;
  return a.normalized();
}

// Detected intervals take the id of the plan pose nearest in up vector.
void MatchPoses(const IngestOptions& o, ResolvedInputs* in, std::vector<RunRecord>* runs) {
  int unmatched = 0;
  const double cos_max = std::cos(o.max_match_angle_deg * kPi / 180);
  for (RunRecord& rec : *runs) {
    const std::optional<Eigen::Vector3d> up = UpFromAccel(rec.stats.mean[0], in->r);
    if (!up) {
      in->notes.push_back(
          "static intervals not matched to the plan: raw counts need a sensor "
          "profile for the accelerometer zero offset");
      return;
    }
    double best = -2;
    int best_id = -1;
    for (const Pose& p : in->plan->poses) {
      if (!p.IsStatic()) continue;
      const double c = p.up.dot(*up);
      if (c > best) {
        best = c;
        best_id = p.id;
      }
    }
    if (best >= cos_max) {
      rec.stats.pose = best_id;
    } else {
      ++unmatched;
    }
  }
  if (unmatched > 0) {
    in->notes.push_back(std::to_string(unmatched) +
                        " static intervals matched no plan pose within " +
                        FormatDouble(o.max_match_angle_deg) + " deg (pose -1)");
  }
}

// True when an axis of the rest's variance is at the quantisation floor
// (quantum^2 / 4: a clipped output, IngestOptions::detect_clipping), where
// its Allan deviation is zero.
bool Collapsed(const Resolved& r, const RunRecord& rest) {
  if (!r.clip_check) return false;
  for (int i = 0; i < 6; ++i) {
    if (rest.stats.cov[i / 3](i % 3, i % 3) <= r.quantum[i] * r.quantum[i] / 4) return true;
  }
  return false;
}

// The longest rest inside plateau p that looks like its static pose runs
// (not a slow motion, not a spinning rate table, not clipped) and is longer
// than `noise_run`; else `noise_run`.
const RunRecord* LongerQualifiedRest(const IngestOptions& o, const Resolved& r, const Plateau& p,
                                     const std::vector<const RunRecord*>& members,
                                     const std::vector<RunRecord>& rests,
                                     const RunRecord* noise_run) {
  std::vector<double> acc_var, gyr_var;
  std::array<std::vector<double>, 3> gyr_mean;
  for (const RunRecord* run : members) {
    if (!run->is_static || run->stats.n_samples < 2) continue;
    acc_var.push_back(run->stats.cov[0].trace() / 3);
    gyr_var.push_back(run->stats.cov[1].trace() / 3);
    for (int k = 0; k < 3; ++k) gyr_mean[k].push_back(run->stats.mean[1][k]);
  }
  if (acc_var.empty()) return noise_run;
  const double ma = Median(acc_var), mg = Median(gyr_var);
  std::array<double, 3> mm;
  for (int k = 0; k < 3; ++k) mm[k] = Median(gyr_mean[k]);
  for (const RunRecord& rest : rests) {
    const double mid = 0.5 * (rest.stats.t_start_s + rest.stats.t_end_s);
    if (mid < p.t_start_s || mid > p.t_end_s) continue;
    bool ok = rest.stats.cov[0].trace() / 3 <= o.rest_variance_factor * ma &&
              rest.stats.cov[1].trace() / 3 <= o.rest_variance_factor * mg && !Collapsed(r, rest);
    for (int k = 0; k < 3 && ok; ++k) {
      ok = std::abs(rest.stats.mean[1][k] - mm[k]) <= o.rest_gyro_sigmas * std::sqrt(mg);
    }
    if (ok && (noise_run == nullptr || rest.stats.n_samples > noise_run->stats.n_samples)) {
      noise_run = &rest;
    }
  }
  return noise_run;
}

// The plateau of one span from its runs (time order, at least one); its
// noise from the longest static run with a curve or qualified rest.
Plateau BuildPlateau(const IngestOptions& o, const Resolved& r, const PlateauSpan& span,
                     const std::vector<const RunRecord*>& members,
                     const std::vector<RunRecord>& rests, AssembledPlateaus* out) {
  Plateau p;
  p.index = static_cast<int>(out->plateaus.size());
  p.temp_known = r.has_temp;
  double wsum = 0, tsum = 0;
  p.temp_min_c = std::numeric_limits<double>::infinity();
  p.temp_max_c = -p.temp_min_c;
  const RunRecord* noise_run = nullptr;
  for (const RunRecord* rec : members) {
    p.poses.push_back(rec->stats);
    const double w = static_cast<double>(rec->stats.n_samples);
    wsum += w;
    tsum += w * rec->stats.temp_c;
    p.temp_min_c = std::min(p.temp_min_c, rec->temp_min);
    p.temp_max_c = std::max(p.temp_max_c, rec->temp_max);
    if (rec->noise && (noise_run == nullptr || rec->stats.n_samples > noise_run->stats.n_samples)) {
      noise_run = rec;
    }
  }
  p.temp_c = r.has_temp ? tsum / wsum : 0;
  if (!r.has_temp) p.temp_min_c = p.temp_max_c = 0;
  p.t_start_s = std::min(span.t_start_s, p.poses.front().t_start_s);
  p.t_end_s = std::max(span.t_end_s, p.poses.back().t_end_s);
  noise_run = LongerQualifiedRest(o, r, p, members, rests, noise_run);
  if (noise_run) {
    p.noise = noise_run->noise;
    ++out->noise_plateaus;
    out->noise_rows += noise_run->stats.n_samples;
    if (r.has_pose && noise_run->stats.pose < 0) {
      out->noise_rows_labelled_moving += noise_run->stats.n_samples;
    }
  }
  return p;
}

// Motion segments between consecutive stored runs of one plateau go to it.
void AttachMotion(const std::vector<int>& run_plateau, const std::vector<int>& plateau_of_span,
                  const std::vector<long long>& run_index_in_plateau, PassResults* res,
                  AssembledPlateaus* out) {
  for (MotionRecord& m : res->motion) {
    if (m.to_run >= res->runs.size()) continue;
    const int pa = run_plateau[m.from_run], pb = run_plateau[m.to_run];
    if (pa < 0 || pa != pb) continue;
    // A run left out by the checks (CheckRuns) has no index in the plateau.
    if (run_index_in_plateau[m.from_run] < 0 || run_index_in_plateau[m.to_run] < 0) continue;
    Plateau& p = out->plateaus[static_cast<size_t>(plateau_of_span[static_cast<size_t>(pa)])];
    m.segment.from = static_cast<int>(run_index_in_plateau[m.from_run]);
    m.segment.to = static_cast<int>(run_index_in_plateau[m.to_run]);
    // Only consecutive stored runs bracket a motion.
    if (m.segment.to != m.segment.from + 1) continue;
    p.motion.push_back(std::move(m.segment));
    ++out->motion_kept;
  }
}

}  // namespace

AssembledPlateaus AssemblePlateaus(const IngestOptions& o, const std::vector<std::string>& logs,
                                   ResolvedInputs* in, PassResults* res) {
  const Resolved& r = in->r;
  std::vector<RunRecord>& runs = res->runs;
  if (runs.empty()) ThrowNoRuns(logs[0], r, res->rejected);
  AssembledPlateaus out;
  // ---- spans and the span of each run
  std::vector<PlateauSpan> spans;
  std::vector<int> run_plateau(runs.size(), -1);
  if (!r.has_temp) {
    spans = WholeLog(*res);
    std::fill(run_plateau.begin(), run_plateau.end(), 0);
    in->notes.push_back("the log has no temperature: one plateau, temperature unknown");
  } else if (o.plateau.ramp_bin_c > 0) {
    std::vector<RunSpan> rs;
    for (const RunRecord& rec : runs) {
      rs.push_back({rec.stats.t_start_s, rec.stats.t_end_s, rec.stats.temp_c});
    }
    run_plateau = GroupRampRuns(rs, res->trace, o.plateau, &spans);
    out.ramp_bins = true;
  } else {
    spans = StableSpans(o, logs[0], *res, &run_plateau);
  }
  if (r.detector && in->plan) MatchPoses(o, in, &runs);

  // ---- plateaus (without the runs the checks leave out)
  std::vector<std::optional<ExcludedPose>> excluded = CheckRuns(o, *in, runs);
  std::vector<std::vector<const RunRecord*>> members(spans.size());
  std::vector<long long> run_index_in_plateau(runs.size(), -1);
  for (size_t i = 0; i < runs.size(); ++i) {
    if (run_plateau[i] < 0) {
      res->rejected[kOutsidePlateau] += runs[i].stats.n_samples;
      continue;
    }
    if (excluded[i]) {
      const bool clipped = excluded[i]->reason == PoseExclusion::kClipped;
      res->rejected[clipped ? kClipped : kPoseLabel] += runs[i].stats.n_samples;
      continue;
    }
    auto& m = members[static_cast<size_t>(run_plateau[i])];
    run_index_in_plateau[i] = static_cast<long long>(m.size());
    m.push_back(&runs[i]);
    out.rows_used += runs[i].stats.n_samples;
  }
  std::vector<int> plateau_of_span(spans.size(), -1);
  int empty_spans = 0;
  for (size_t s = 0; s < spans.size(); ++s) {
    if (members[s].empty()) {
      ++empty_spans;
      continue;
    }
    plateau_of_span[s] = static_cast<int>(out.plateaus.size());
    out.plateaus.push_back(BuildPlateau(o, r, spans[s], members[s], res->rests, &out));
  }
  if (empty_spans > 0) {
    in->notes.push_back(std::to_string(empty_spans) +
                        " stable temperature periods without settled poses left out");
  }
  for (size_t i = 0; i < runs.size(); ++i) {
    if (run_plateau[i] < 0 || !excluded[i]) continue;
    excluded[i]->plateau = plateau_of_span[static_cast<size_t>(run_plateau[i])];
    out.excluded.push_back(std::move(*excluded[i]));
  }
  if (out.plateaus.empty() && !out.excluded.empty()) ThrowAllExcluded(logs[0], out.excluded);
  std::vector<double> temps;
  for (const Plateau& p : out.plateaus) temps.push_back(p.temp_c);
  const std::vector<PlateauDirection> dirs = PlateauDirections(temps);
  for (size_t i = 0; i < out.plateaus.size(); ++i) {
    out.plateaus[i].direction = dirs[i];
  }

  // ---- motion
  AttachMotion(run_plateau, plateau_of_span, run_index_in_plateau, res, &out);
  if (res->motion_dropped > 0) {
    in->notes.push_back(std::to_string(res->motion_dropped) +
                        " motion segments left out: the gyroscope saturated during the motion");
  }
  if (res->motion_capped) {
    in->notes.push_back("motion samples capped at " + std::to_string(o.max_motion_samples) +
                        ": later motion segments left out");
  }
  return out;
}

}  // namespace chambercal::ingest::internal
