#include "report/report.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <optional>
#include <thread>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/profile.h"
#include "report/datasheet_pdf.h"
#include "report/document.h"
#include "report/figures.h"
#include "report/html_page.h"
#include "report/limits.h"
#include "report/model_scope.h"
#include "report/quantities.h"
#include "report/staging_dir.h"
#include "report/text.h"

namespace chambercal::report {
namespace {

const char* const kAxes[] = {"x", "y", "z"};

std::string Temp(double t) { return FormatFixed(t, 1) + " °C"; }

std::string Duration(double s) {
  if (!std::isfinite(s) || s < 0) return "n/a";
  const long long total = std::llround(s);
  const long long h = total / 3600, m = (total % 3600) / 60, sec = total % 60;
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%lld h %02lld min %02lld s", h, m, sec);
  return buf;
}

std::string Count(long long n) {
  // Thin-space thousands separators are hard to copy; plain digits.
  return std::to_string(n);
}

Cell C(std::string text, CellClass cls = CellClass::kNormal) {
  return Cell{std::move(text), cls, {}};
}

Cell StatusCell(CheckStatus s) {
  switch (s) {
    case CheckStatus::kPass:
      return C("PASS", CellClass::kPass);
    case CheckStatus::kFail:
      return C("FAIL", CellClass::kFail);
    case CheckStatus::kNotEvaluated:
      return C("n/a", CellClass::kMuted);
  }
  return C("?");
}

Cell ValueCell(const ValueSigma& v, double scale = 1) {
  if (!std::isfinite(v.value)) return C("n/a", CellClass::kMuted);
  return C(FormatWithSigma(v.value * scale, std::isfinite(v.sigma) ? v.sigma * scale : 0, 6));
}

Cell Num(double v, int significant = 3) {
  if (!std::isfinite(v)) return C("n/a", CellClass::kMuted);
  return C(FormatCompact(v, significant));
}

const char* SensorTitle(Sensor s) { return s == Sensor::kAccel ? "Accelerometer" : "Gyroscope"; }

void CheckConsistent(const ReportOptions& o, const PlateausArtifact& p, const FitArtifact& f,
                     const ThermalModel& m) {
  if (f.unit_id != p.unit_id) {
    ThrowInput(
        {o.fit_path, 0, 0},
        "fit is for unit '" + f.unit_id + "' but the plateaus are for unit '" + p.unit_id + "'",
        "pass the plateaus, fit and model of the same unit");
  }
  if (m.unit_id != p.unit_id) {
    ThrowInput(
        {o.model_path, 0, 0},
        "model is for unit '" + m.unit_id + "' but the plateaus are for unit '" + p.unit_id + "'",
        "pass the plateaus, fit and model of the same unit");
  }
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    if (m.units[si] != p.units[si] || f.units[si] != p.units[si]) {
      ThrowInput({o.model_path, 0, 0},
                 std::string(SensorName(s)) + " output units disagree between the artifacts ('" +
                     p.units[si] + "', '" + f.units[si] + "', '" + m.units[si] + "')",
                 "regenerate fit and model from these plateaus");
    }
  }
}

// ---------------------------------------------------------------- tables
Table ChecksTable(const std::vector<Check>& checks, const Limits& limits) {
  Table t;
  t.title = "Pass/fail checks";
  t.header = {"Sensor", "Check", "Measured", "Limit", "Result", "Detail"};
  // Failures first: a bad unit's reasons are the first thing on the page.
  std::vector<const Check*> order;
  for (const Check& c : checks) {
    if (c.kind == CheckKind::kLimit) order.push_back(&c);
  }
  auto rank = [](CheckStatus s) {
    return s == CheckStatus::kFail ? 0 : (s == CheckStatus::kPass ? 1 : 2);
  };
  std::stable_sort(order.begin(), order.end(), [&](const Check* a, const Check* b) {
    return rank(a->status) < rank(b->status);
  });
  for (const Check* c : order) {
    t.rows.push_back({C(c->sensor), C(c->name), C(c->measured), C(c->limit), StatusCell(c->status),
                      C(c->detail, CellClass::kMuted)});
  }
  t.note = "Limits: " + limits.name + " — " + limits.source +
           ". n/a: the quantity is not available and does not fail the unit.";
  t.pdf_weights = {0.7, 3.1, 1.5, 1.2, 0.7, 2.0};
  return t;
}

// The consistency checks, apart from the limits: their failure voids the
// calibration (the data or the model is wrong) rather than rejecting the unit.
Table ConsistencyTable(const std::vector<Check>& checks) {
  Table t;
  t.title = "Data / model consistency";
  t.header = {"Sensor", "Check", "Measured", "Required", "Result", "Detail"};
  for (const Check& c : checks) {
    if (c.kind != CheckKind::kConsistency) continue;
    t.rows.push_back({C(c.sensor), C(c.name), C(c.measured), C(c.limit), StatusCell(c.status),
                      C(c.detail, CellClass::kMuted)});
  }
  t.note =
      "Each known-orientation plateau fit's chi-square against its degrees of freedom: a fit with "
      "p below the gate's threshold (1e-6 by default) contradicts its own noise model, so its "
      "parameters are not a calibration. Worst poses: largest studentized leave-one-out residual "
      "(chi-square, 3 dof).";
  t.pdf_weights = {0.7, 3.1, 1.5, 1.2, 0.7, 2.0};
  return t;
}

// The log lines that were not rows (shown only when there are any), and the
// pose runs kept around skipped lines.
std::string BadRowsCell(const PlateausArtifact& p) {
  int runs = 0;
  for (const Plateau& pl : p.plateaus) {
    for (const PoseStats& st : pl.poses) runs += st.bad_rows > 0;
  }
  std::string s = BadRowsText(p.summary.bad_rows, p.summary.bad_rows_listed);
  if (runs > 0) s += "; " + std::to_string(runs) + " pose runs kept around skipped lines";
  return s;
}

// What the accelerometer fit did with the rate table's lever arm (empty when
// no plateau had spinning poses): the sweep's r with 1 sigma, or the spinning
// poses left out or taken without r.
std::string LeverArmCell(const FitArtifact& f, const ThermalModel& m) {
  int excluded = 0, ignored = 0;
  for (const PlateauFit& pf : f.plateaus) {
    const LeverArmFit& l = pf.sensor[static_cast<int>(Sensor::kAccel)].lever_arm;
    if (l.use == LeverArmUse::kExcluded) excluded += l.spinning_poses;
    if (l.use == LeverArmUse::kIgnored) ++ignored;
  }
  std::string s;
  if (m.lever_arm) {
    const Eigen::Vector3d r = 1e3 * m.lever_arm->r_m;
    const Eigen::Vector3d sd = 1e3 * m.lever_arm->covariance.diagonal().cwiseMax(0).cwiseSqrt();
    s = "r = (";
    for (int i = 0; i < 3; ++i) {
      s += (i ? ", " : "") + FormatCompact(r[i], 3) + " ± " + FormatCompact(sd[i], 2);
    }
    s += ") mm (platform frame), estimated with the accelerometer in " +
         std::to_string(m.lever_arm->plateaus) + " plateaus";
  }
  auto add = [&s](const std::string& part) { s += (s.empty() ? "" : "; ") + part; };
  if (excluded > 0) {
    add(std::to_string(excluded) +
        " spinning poses left out of the accelerometer fit (their spins do not determine r)");
  }
  if (ignored > 0) {
    add("taken as zero in " + std::to_string(ignored) +
        " plateaus (--lever-arm ignore): spinning poses bias the accelerometer");
  }
  return s;
}

// The pose runs ingest left out (clipped, pose label): a count row and one
// row per run (shown only when there are any).
void AddExcludedPoseRows(const PlateausArtifact& p, Table* t) {
  const std::vector<ExcludedPose>& ex = p.summary.excluded_poses;
  if (ex.empty()) return;
  t->rows.push_back({C("Poses left out", CellClass::kStrong), C(ExcludedPosesText(ex, 0))});
  for (const ExcludedPose& e : ex) {
    t->rows.push_back(
        {C("Left out: " + std::string(PoseExclusionName(e.reason)), CellClass::kStrong),
         C(ExcludedPoseText(e))});
  }
}

Table ConditionsTable(const ReportOptions& o, const PlateausArtifact& p, const FitArtifact& f,
                      const ThermalModel& m, const SensorProfile* profile) {
  Table t;
  t.title = "Test conditions";
  t.header = {"Item", "Value"};
  auto row = [&](const std::string& k, const std::string& v, CellClass cls = CellClass::kNormal) {
    t.rows.push_back({C(k, CellClass::kStrong), C(v, cls)});
  };
  row("Unit", p.unit_id);
  row("Sensor profile", profile ? profile->Identity() + " — " + profile->description
                                : p.sensor_profile + " (profile not loaded)");
  row("Output units", "accelerometer: " + p.units[0] + ", gyroscope: " + p.units[1]);
  std::string mode = f.mode;
  for (const PlateauFit& pf : f.plateaus) {
    for (const SensorFit& sf : pf.sensor) {
      if (!sf.gauge.empty() && mode.find(sf.gauge) == std::string::npos)
        mode += " (gauge: " + sf.gauge + ")";
    }
  }
  row("Fit mode", mode);
  double tmin = INFINITY, tmax = -INFINITY;
  int heating = 0, cooling = 0, first = 0, pose_runs = 0;
  for (const Plateau& pl : p.plateaus) {
    tmin = std::min(tmin, pl.temp_c);
    tmax = std::max(tmax, pl.temp_c);
    heating += pl.direction == PlateauDirection::kHeating;
    cooling += pl.direction == PlateauDirection::kCooling;
    first += pl.direction == PlateauDirection::kFirst;
    pose_runs += static_cast<int>(pl.poses.size());
  }
  double trmin = INFINITY, trmax = -INFINITY;
  for (double v : p.trace_temp_c) {
    trmin = std::min(trmin, v);
    trmax = std::max(trmax, v);
  }
  row("Plateau temperatures", p.plateaus.empty() ? "none" : Temp(tmin) + " to " + Temp(tmax));
  if (trmin <= trmax) row("Sensor temperature (log)", Temp(trmin) + " to " + Temp(trmax));
  int not_conv = 0;
  for (const PlateauFit& pf : f.plateaus)
    not_conv += !(pf.sensor[0].converged && pf.sensor[1].converged);
  row("Plateaus",
      std::to_string(p.plateaus.size()) + " (" + std::to_string(first) + " first, " +
          std::to_string(heating) + " heating, " + std::to_string(cooling) + " cooling); " +
          std::to_string(f.plateaus.size()) + " fitted, " + std::to_string(not_conv) +
          " not converged",
      not_conv ? CellClass::kFail : CellClass::kNormal);
  int stat = 0, rot = 0;
  for (const Pose& pose : p.plan.poses) (pose.IsStatic() ? stat : rot) += 1;
  row("Pose plan", std::to_string(p.plan.poses.size()) + " poses (" + std::to_string(stat) +
                       " static, " + std::to_string(rot) + " rotating); " +
                       std::to_string(pose_runs) + " settled pose runs in the log");
  row("Reference temperature", "T_ref = " + Temp(m.t_ref_c));
  row("Model validity range", Temp(m.t_min_c) + " to " + Temp(m.t_max_c) +
                                  (m.criterion.empty() ? "" : "; order chosen by " + m.criterion));
  row("Sample rate", FormatCompact(p.summary.rate_hz, 4) + " Hz");
  row("Duration", Duration(p.summary.duration_s));
  row("Rows read / used", Count(p.summary.rows_read) + " / " + Count(p.summary.rows_used));
  for (const auto& [reason, n] : p.summary.rejected) {
    const double pct = p.summary.rows_read > 0 ? 100.0 * static_cast<double>(n) /
                                                     static_cast<double>(p.summary.rows_read)
                                               : NAN;
    row("Rejected: " + reason,
        Count(n) + " rows" + (std::isfinite(pct) ? " (" + FormatCompact(pct, 3) + " %)" : ""));
  }
  if (p.summary.rejected.empty()) row("Rejected", "none");
  if (!p.summary.bad_rows.empty()) row("Bad log lines", BadRowsCell(p));
  AddExcludedPoseRows(p, &t);
  row("Local gravity", FormatCompact(p.gravity_mps2, 7) + " m/s²");
  const std::string lever = LeverArmCell(f, m);
  if (!lever.empty()) row("Rate-table lever arm", lever);
  for (const auto& file : p.summary.files) row("Log file", file);
  if (!o.plateaus_path.empty()) row("Plateaus artifact", o.plateaus_path);
  if (!o.fit_path.empty()) row("Fit artifact", o.fit_path);
  if (!o.model_path.empty()) row("Model artifact", o.model_path);
  t.pdf_weights = {1.3, 3.7};
  return t;
}

// A leave-one-plateau-out RMS cell; 0 means not computed (a joint model whose
// order differs from the two-stage regression's, or too few plateaus).
Cell LooCell(double v, const std::string& unit) {
  if (v == 0) return C("–", CellClass::kMuted);
  return C(FormatCompact(v, 3) + " " + unit);
}

Table ParameterTable(const SensorQuantities& q, const std::string& tref) {
  Table t;
  t.title = std::string(SensorTitle(q.sensor)) + ": parameters at T_ref = " + tref;
  t.header = {"Parameter", "Value ± 1σ", "Unit", "Slope ± 1σ", "Unit", "Box", "Order", "LOO RMS"};
  for (int a = 0; a < 3; ++a) {
    t.rows.push_back({C(std::string("k_") + kAxes[a] + " sensitivity", CellClass::kStrong),
                      ValueCell(q.sensitivity[a]), C(q.sensitivity_unit),
                      ValueCell(q.sensitivity_slope_ppm[a]), C("ppm/°C"),
                      Num(q.sensitivity_box_ppm[a]), C(std::to_string(q.order[kKx + a])),
                      LooCell(q.loo_rms[kKx + a], "ppm")});
  }
  for (int a = 0; a < 3; ++a) {
    t.rows.push_back(
        {C(std::string("b_") + kAxes[a] + " bias", CellClass::kStrong), ValueCell(q.bias[a]),
         C(q.bias_unit), ValueCell(q.bias_slope[a]), C(q.bias_tempco_unit), Num(q.bias_box[a]),
         C(std::to_string(q.order[kBx + a])), LooCell(q.loo_rms[kBx + a], q.bias_unit)});
  }
  for (int j = 0; j < 6; ++j) {
    t.rows.push_back({C(ParamNames()[kAlphaXY + j], CellClass::kStrong), ValueCell(q.alpha_mrad[j]),
                      C("mrad"), ValueCell(q.alpha_slope_urad[j]), C("µrad/°C"),
                      C("–", CellClass::kMuted), C(std::to_string(q.order[kAlphaXY + j])),
                      LooCell(q.loo_rms[kAlphaXY + j], "mrad")});
  }
  t.note =
      "Value and slope (d/dT at T_ref) from the thermal model, a polynomial in T − T_ref, "
      "with 1σ from its coefficient covariance; alpha: misalignment angles of the paper's "
      "eq. 1. Box: thermal coefficient (max − min) / (T_max − T_min) of the model over its "
      "validity range, in ppm/°C (sensitivity) or " +
      q.bias_tempco_unit +
      " (bias). LOO RMS: leave-one-plateau-out prediction error "
      "of the per-parameter regression (–: not computed, e.g. for a joint model whose order "
      "was chosen on the pose data).";
  return t;
}

Table ResidualTable(const UnitQuantities& q) {
  Table t;
  t.title = "Residual RMS over the converged plateaus";
  t.header = {"Sensor",      "Unit",       "Train after", "Test after",     "Train before",
              "Test before", "Worst test", "Compensated", "Frozen at T_ref"};
  for (const SensorQuantities& s : q.sensor) {
    t.rows.push_back({C(SensorTitle(s.sensor), CellClass::kStrong),
                      C(s.rms_unit.empty() ? s.error_unit : s.rms_unit), Num(s.rms_train_all),
                      Num(s.rms_test_all), Num(s.rms_raw_train_all), Num(s.rms_raw_test_all),
                      Num(s.rms_test_worst),
                      C(FormatCompact(s.error_compensated_worst, 3) + " " + s.error_unit),
                      C(FormatCompact(s.error_fixed_worst, 3) + " " + s.error_unit)});
  }
  t.note =
      "RMS residual of the train and test poses after calibration (each plateau's own fit) "
      "and before (nominal parameters of the sensor profile); worst test: the worst plateau "
      "after calibration. A fit on every pose has no test poses: its test RMS is then the "
      "cross-validated one (each pose predicted by the fit without it), or – when not "
      "computed (reference-free mode). Compensated / frozen at T_ref: worst-case error over 26 input "
      "directions at 1 g (accelerometer) or the reference rate (gyroscope) with the thermal "
      "model, or with the model frozen at T_ref, against each plateau's fit (see the "
      "compensation plot).";
  return t;
}

Table NoiseTable(const UnitQuantities& q) {
  Table t;
  t.title = "Noise at the plateau nearest T_ref";
  t.header = {"Sensor", "Plateau", "Axis", "Noise density", "Random walk", "Bias instability"};
  for (const SensorQuantities& s : q.sensor) {
    if (s.noise.empty()) continue;
    const NoiseQuantities* best = &s.noise[0];
    for (const NoiseQuantities& n : s.noise) {
      if (std::fabs(n.temp_c - q.t_ref_c) < std::fabs(best->temp_c - q.t_ref_c)) best = &n;
    }
    for (int a = 0; a < 3; ++a) {
      t.rows.push_back({C(SensorTitle(s.sensor), CellClass::kStrong),
                        C(std::to_string(best->plateau) + " (" + Temp(best->temp_c) + ")"),
                        C(kAxes[a]), C(FormatCompact(best->density[a], 3) + " " + s.density_unit),
                        C(FormatCompact(best->random_walk[a], 3) + " " + s.random_walk_unit +
                          (s.sensor == Sensor::kAccel ? " (VRW)" : " (ARW)")),
                        C(FormatCompact(best->bias_instability[a], 3) + " " + s.instability_unit)});
    }
  }
  t.note =
      "From the overlapping Allan deviation of a static interval: white-noise density, the "
      "random walk it implies (density × 60 per √h), and the flicker floor (bias "
      "instability).";
  return t;
}

Table PlateauTable(const UnitQuantities& q) {
  Table t;
  t.title = "Solver status per plateau";
  t.header = {"Plateau",        "Temp.",       "Direction", "Accel status", "Iter.",
              "Accel test RMS", "Gyro status", "Iter.",     "Gyro test RMS"};
  const auto& a = q.sensor[0].plateaus;
  const auto& g = q.sensor[1].plateaus;
  for (size_t i = 0; i < a.size() && i < g.size(); ++i) {
    auto status = [](const PlateauQuantities& p) {
      return C(p.converged ? p.status : "NOT CONVERGED: " + p.status,
               p.converged && !p.inconsistent ? CellClass::kPass : CellClass::kFail);
    };
    auto rms = [](const PlateauQuantities& p) {
      return p.converged ? C(FormatCompact(p.rms_test, 3) + " " + p.rms_unit)
                         : C("–", CellClass::kMuted);
    };
    t.rows.push_back({C(std::to_string(a[i].plateau)), C(Temp(a[i].temp_c)),
                      C(PlateauDirectionName(a[i].direction)), status(a[i]),
                      C(std::to_string(a[i].iterations)), rms(a[i]), status(g[i]),
                      C(std::to_string(g[i].iterations)), rms(g[i])});
  }
  return t;
}

Table NoisePlateauTable(const UnitQuantities& q) {
  Table t;
  t.title = "Noise per plateau (worst axis)";
  t.header = {"Plateau",      "Temperature",          "Accel density", "Accel bias instability",
              "Gyro density", "Gyro bias instability"};
  const auto& a = q.sensor[0].noise;
  const auto& g = q.sensor[1].noise;
  auto worst = [](const std::array<double, 3>& v) {
    double w = NAN;
    for (double x : v) {
      if (std::isfinite(x)) w = std::isfinite(w) ? std::max(w, x) : x;
    }
    return w;
  };
  for (size_t i = 0; i < a.size() && i < g.size(); ++i) {
    t.rows.push_back(
        {C(std::to_string(a[i].plateau)), C(Temp(a[i].temp_c)),
         C(FormatCompact(worst(a[i].density), 3) + " " + q.sensor[0].density_unit),
         C(FormatCompact(worst(a[i].bias_instability), 3) + " " + q.sensor[0].instability_unit),
         C(FormatCompact(worst(g[i].density), 3) + " " + q.sensor[1].density_unit),
         C(FormatCompact(worst(g[i].bias_instability), 3) + " " + q.sensor[1].instability_unit)});
  }
  return t;
}

Table MetadataTable(const PlateausArtifact& p) {
  Table t;
  t.title = "Log metadata";
  t.header = {"Key", "Value"};
  for (const auto& [k, v] : p.metadata) t.rows.push_back({C(k, CellClass::kStrong), C(v)});
  if (p.metadata.empty()) t.rows.push_back({C("(none)", CellClass::kMuted), C("")});
  t.pdf_weights = {1.3, 3.7};
  return t;
}

}  // namespace

std::string ReportSummary::BriefReport() const {
  std::string s = "report " + unit_id + ": " + (pass ? "PASS" : "FAIL");
  const int total = checks_passed + checks_failed + checks_not_evaluated;
  s += " (" + std::to_string(checks_failed) + " of " + std::to_string(total) + " checks failed";
  if (!failed_checks.empty())
    s += ": " + failed_checks.front() + (failed_checks.size() > 1 ? ", ..." : "");
  s += "), " + std::to_string(plateaus) + " plateaus";
  if (plateaus_not_converged)
    s += " (" + std::to_string(plateaus_not_converged) + " not converged)";
  s += ", " + std::to_string(files.size()) + " files";
  if (pdf_pages) s += ", " + std::to_string(pdf_pages) + "-page datasheet";
  if (!warnings.empty()) s += ", " + std::to_string(warnings.size()) + " warnings";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", seconds);
  s += " -> " + out_dir + " in " + buf + " s";
  return s;
}

ReportSummary WriteReport(const ReportOptions& options, const PlateausArtifact& plateaus,
                          const FitArtifact& fit, const ThermalModel& model,
                          const std::string& out_dir) {
  const auto t_start = std::chrono::steady_clock::now();
  if (!(options.plot_width_in > 0) || !(options.dpi > 0)) {
    throw Error(ErrorKind::kUsage, "plot_width_in and dpi must be positive");
  }
  CheckConsistent(options, plateaus, fit, model);
  if (options.threads < 0) throw Error(ErrorKind::kUsage, "threads must be >= 0");
  const int threads =
      options.threads > 0
          ? options.threads
          : static_cast<int>(std::clamp(std::thread::hardware_concurrency(), 1u, 4u));
  ReportSummary summary;
  summary.unit_id = plateaus.unit_id;
  summary.out_dir = out_dir;

  // ---- profile and limits
  std::optional<SensorProfile> profile;
  std::vector<std::string> warnings;
  if (options.use_profile && !plateaus.sensor_profile.empty()) {
    const std::string dir =
        options.profiles_dir.empty() ? DefaultProfilesDir() : options.profiles_dir;
    try {
      profile = LoadProfile(plateaus.sensor_profile, dir);
    } catch (const Error& e) {
      warnings.push_back("sensor profile '" + plateaus.sensor_profile + "' not loaded (" +
                         e.message() +
                         "): biases are shown without a nominal zero offset and default limits "
                         "come from the sensor class only");
    }
  }
  const Limits limits = options.limits_path.empty()
                            ? DefaultLimits(plateaus.sensor_profile, profile ? &*profile : nullptr)
                            : ReadLimits(options.limits_path);
  summary.limits_source = limits.source;

  // ---- quantities and checks
  QuantityOptions qopt;
  qopt.reference_rate_dps = options.reference_rate_dps;
  if (profile) {
    for (Sensor s : kSensors)
      qopt.zero_counts[static_cast<int>(s)] = profile->Channel(s).zero_counts;
  }
  const UnitQuantities q = ComputeQuantities(model, &fit, &plateaus, qopt);
  for (const auto& w : q.warnings) warnings.push_back(w);
  std::vector<Check> checks = EvaluateLimits(limits, q);
  ApplyModelScope(model, &checks);
  for (const std::string& line : ModelScopeLines(model)) warnings.push_back(line);
  summary.pass = Passed(checks);
  for (const Check& c : checks) {
    if (c.status == CheckStatus::kPass) ++summary.checks_passed;
    if (c.status == CheckStatus::kNotEvaluated) ++summary.checks_not_evaluated;
    if (c.status == CheckStatus::kFail) {
      ++summary.checks_failed;
      summary.failed_checks.push_back(c.sensor + ": " + c.name + " = " + c.measured + " (" +
                                      c.limit + ")");
    }
  }
  summary.plateaus = static_cast<int>(fit.plateaus.size());
  for (const PlateauFit& pf : fit.plateaus) {
    for (Sensor s : kSensors) {
      const SensorFit& f = pf.sensor[static_cast<int>(s)];
      if (!f.converged) {
        warnings.push_back("plateau " + std::to_string(pf.plateau) + " (" + Temp(pf.temp_c) +
                           "): " + SensorName(s) + " fit did not converge: " + f.status);
      }
    }
    summary.plateaus_not_converged += !(pf.sensor[0].converged && pf.sensor[1].converged);
  }
  if (fit.plateaus.size() != plateaus.plateaus.size()) {
    warnings.push_back("the fit has " + std::to_string(fit.plateaus.size()) +
                       " plateaus, the plateaus artifact " +
                       std::to_string(plateaus.plateaus.size()));
  }

  // ---- document
  Document doc;
  doc.title = "IMU datasheet: unit " + plateaus.unit_id;
  {
    double tmin = INFINITY, tmax = -INFINITY;
    for (const Plateau& p : plateaus.plateaus) {
      tmin = std::min(tmin, p.temp_c);
      tmax = std::max(tmax, p.temp_c);
    }
    doc.subtitle =
        "Sensor profile " + plateaus.sensor_profile +
        (profile && !profile->description.empty() ? " (" + profile->description + ")" : "") +
        " · " + std::to_string(plateaus.plateaus.size()) + " plateaus" +
        (tmin <= tmax ? ", " + Temp(tmin) + " to " + Temp(tmax) : "") + " · T_ref " +
        Temp(model.t_ref_c);
  }
  doc.has_verdict = true;
  doc.pass = summary.pass;
  const int total_checks = static_cast<int>(checks.size());
  doc.verdict_detail =
      summary.pass ? "all " + std::to_string(summary.checks_passed) + " evaluated checks passed"
                   : std::to_string(summary.checks_failed) + " of " + std::to_string(total_checks) +
                         " checks failed";
  for (const Check& c : checks) {
    if (c.kind == CheckKind::kConsistency && c.status == CheckStatus::kFail) {
      doc.verdict_detail += "; " + c.sensor + " data / model consistency failed: the data or the "
                            "model is wrong, the calibration is void";
    }
  }
  doc.warnings = warnings;
  doc.footer = "chambercal datasheet · unit " + plateaus.unit_id + " · limits: " + limits.name;
  if (options.write_pdf) doc.links.push_back({"Datasheet (PDF)", "datasheet.pdf"});

  const double width_pt = options.plot_width_in * 72;
  doc.figures = UnitFigures(plateaus, fit, model, q, qopt, limits, width_pt);
  if (options.aging.dates.size() >= 2) doc.figures.push_back(AgingFigure(options.aging, width_pt));
  const std::string tref = Temp(model.t_ref_c);

  doc.blocks.push_back(Heading("Summary"));
  const Table consistency = ConsistencyTable(checks);
  if (!consistency.rows.empty()) doc.blocks.push_back(TableBlock(consistency));
  doc.blocks.push_back(TableBlock(ChecksTable(checks, limits)));
  doc.blocks.push_back(
      TableBlock(ConditionsTable(options, plateaus, fit, model, profile ? &*profile : nullptr)));
  doc.blocks.push_back(PageBreak());
  doc.blocks.push_back(Heading("Calibration"));
  for (const SensorQuantities& s : q.sensor)
    doc.blocks.push_back(TableBlock(ParameterTable(s, tref)));
  doc.blocks.push_back(TableBlock(ResidualTable(q)));
  bool any_noise = false;
  for (const SensorQuantities& s : q.sensor) any_noise = any_noise || !s.noise.empty();
  if (any_noise) {
    doc.blocks.push_back(TableBlock(NoiseTable(q)));
  } else {
    doc.blocks.push_back(
        Paragraph("No noise statistics in the plateaus artifact (no static "
                  "interval long enough for an Allan deviation)."));
  }
  doc.blocks.push_back(PageBreak());
  doc.blocks.push_back(Heading("Plots"));
  for (size_t i = 0; i < doc.figures.size(); ++i)
    doc.blocks.push_back(FigureBlock(static_cast<int>(i)));
  doc.blocks.push_back(PageBreak());
  doc.blocks.push_back(Heading("Details"));
  doc.blocks.push_back(TableBlock(PlateauTable(q)));
  if (any_noise) doc.blocks.push_back(TableBlock(NoisePlateauTable(q)));
  doc.blocks.push_back(TableBlock(MetadataTable(plateaus)));

  // ---- write
  // Figures are rasterised and encoded by `threads - 1` workers (each takes
  // the next figure) while this thread draws the PDF and then joins them;
  // every file is a function of its figure only, so the output does not
  // depend on the thread count.
  const size_t n_fig = doc.figures.size();
  std::vector<std::string> pngs(n_fig);
  std::vector<std::exception_ptr> fig_errors(n_fig);
  std::atomic<size_t> next_fig{0};
  auto encode_figures = [&] {
    for (size_t i; (i = next_fig.fetch_add(1)) < n_fig;) {
      try {
        const NamedFigure& f = doc.figures[i];
        pngs[i] = EncodePng(Rasterize(f.figure, f.width_pt, f.height_pt, options.dpi), options.dpi);
      } catch (...) {
        fig_errors[i] = std::current_exception();
      }
    }
  };
  std::vector<std::thread> workers;
  std::string pdf;
  std::exception_ptr pdf_error;
  {
    struct JoinAll {
      std::vector<std::thread>& w;
      ~JoinAll() {
        for (std::thread& t : w)
          if (t.joinable()) t.join();
      }
    } join_workers{workers};
    for (int k = 1; k < std::min(threads, static_cast<int>(n_fig) + 1); ++k)
      workers.emplace_back(encode_figures);
    if (options.write_pdf) {
      try {
        pdf = RenderPdf(doc, PdfOptions{}, &summary.pdf_pages);
      } catch (...) {
        pdf_error = std::current_exception();
      }
    }
    encode_figures();  // this thread helps with what is left
  }
  for (const std::exception_ptr& e : fig_errors)
    if (e) std::rethrow_exception(e);
  if (pdf_error) std::rethrow_exception(pdf_error);

  StagingDirectory staging(out_dir);
  std::vector<std::string> sources;
  for (size_t i = 0; i < n_fig; ++i) {
    const NamedFigure& f = doc.figures[i];
    WriteFileAtomic(staging.File(f.file), pngs[i]);
    summary.files.push_back(f.file);
    sources.push_back(options.embed_images ? "data:image/png;base64," + Base64(pngs[i]) : f.file);
  }
  WriteFileAtomic(staging.File("index.html"), RenderHtml(doc, sources));
  summary.files.push_back("index.html");
  if (options.write_pdf) {
    WriteFileAtomic(staging.File("datasheet.pdf"), pdf);
    summary.files.push_back("datasheet.pdf");
  }
  staging.Commit();
  std::sort(summary.files.begin(), summary.files.end());
  summary.warnings = warnings;
  summary.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return summary;
}

}  // namespace chambercal::report
