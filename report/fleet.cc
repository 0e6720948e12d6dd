#include "report/fleet.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/profile.h"
#include "core/text_util.h"
#include "report/datasheet_pdf.h"
#include "report/document.h"
#include "report/html_page.h"
#include "report/limits.h"
#include "report/outlier_threshold.h"
#include "report/plot.h"
#include "report/quantities.h"
#include "report/staging_dir.h"
#include "report/text.h"

namespace chambercal::report {
namespace fs = std::filesystem;
namespace {

const char* const kAxes[] = {"x", "y", "z"};
const char* const kAlpha[] = {"alpha_xy", "alpha_xz", "alpha_yx",
                              "alpha_yz", "alpha_zx", "alpha_zy"};

Cell C(std::string text, CellClass cls = CellClass::kNormal, std::string href = {}) {
  return Cell{std::move(text), cls, std::move(href)};
}

std::string Num(double v) { return std::isfinite(v) ? FormatCompact(v, 4) : "n/a"; }

// A metric and the limit that applies to it (|value| <= limit), if any.
struct MetricSpec {
  FleetMetric metric;
  double limit = NAN;
};

std::string Substitute(std::string pattern, const std::string& key, const std::string& value) {
  size_t pos = 0;
  while ((pos = pattern.find(key, pos)) != std::string::npos) {
    pattern.replace(pos, key.size(), value);
    pos += value.size();
  }
  return pattern;
}

// Deterministic jitter in [-0.5, 0.5) for unit k (golden-ratio sequence).
double Jitter(size_t k) {
  const double v = static_cast<double>(k) * 0.6180339887498949;
  return v - std::floor(v) - 0.5;
}

// One strip-plot panel: a column of points per metric.
void StripPanel(Axes& ax, const std::vector<const MetricSpec*>& specs,
                const std::vector<std::string>& labels, const std::vector<bool>& unit_pass,
                const std::vector<std::string>& ids) {
  std::vector<double> tick_x;
  std::vector<double> px, py, fx, fy, ox, oy, mx, my, me;
  double limit = NAN;
  for (size_t c = 0; c < specs.size(); ++c) {
    const FleetMetric& m = specs[c]->metric;
    tick_x.push_back(static_cast<double>(c));
    if (std::isfinite(specs[c]->limit)) limit = specs[c]->limit;
    for (size_t k = 0; k < m.values.size(); ++k) {
      const double v = m.values[k];
      if (!std::isfinite(v)) continue;
      const double x = static_cast<double>(c) + 0.42 * Jitter(k);
      (unit_pass[k] ? px : fx).push_back(x);
      (unit_pass[k] ? py : fy).push_back(v);
    }
    for (int k : m.outliers) {
      const double x = static_cast<double>(c) + 0.42 * Jitter(static_cast<size_t>(k));
      ox.push_back(x);
      oy.push_back(m.values[static_cast<size_t>(k)]);
      ax.Annotate(x, m.values[static_cast<size_t>(k)], ids[static_cast<size_t>(k)], false, 0, 0,
                  FailColor(), 7);
    }
    if (m.n > 0) {
      mx.push_back(static_cast<double>(c) + 0.34);
      my.push_back(m.mean);
      me.push_back(m.std);
    }
  }
  ax.SetXTicks(tick_x, labels);
  Style ring;
  ring.color = FailColor();
  ring.marker = MarkerShape::kCircle;
  ring.filled = false;
  ring.marker_size_pt = 10;
  if (!ox.empty()) ax.Markers(ox, oy, ring, "outlier (|robust z| > threshold)");
  Style pass = PaletteStyle(0);
  pass.marker_size_pt = 4.5;
  Style fail;
  fail.color = FailColor();
  fail.marker = MarkerShape::kSquare;
  fail.filled = false;
  fail.marker_size_pt = 4.5;
  if (!px.empty()) ax.Markers(px, py, pass, "unit (pass)");
  if (!fx.empty()) ax.Markers(fx, fy, fail, "unit (fail)");
  Style mean;
  mean.color = NeutralColor();
  mean.marker = MarkerShape::kDiamond;
  mean.marker_size_pt = 5.5;
  if (!mx.empty()) ax.ErrorBars(mx, my, me, mean, "fleet mean ± 1σ");
  if (std::isfinite(limit)) {
    Style ls;
    ls.color = FailColor();
    ls.marker = MarkerShape::kNone;
    ls.dash = DashPattern::kDashDot;
    ls.line_width_pt = 1.0;
    ax.HLine(limit, ls, "limit", false);
    ax.HLine(-limit, ls, "limit", false);
  }
  if (px.empty() && fx.empty()) ax.SetNote("no data");
}

}  // namespace

void ComputeFleetStatistics(const FleetOptions& options, int metrics_scored, FleetMetric* m) {
  std::vector<double> v;
  for (double x : m->values) {
    if (std::isfinite(x)) v.push_back(x);
  }
  m->n = static_cast<int>(v.size());
  m->z.assign(m->values.size(), NAN);
  m->outliers.clear();
  m->outliers_evaluated = false;
  if (v.empty()) {
    m->mean = m->std = m->min = m->max = m->median = m->mad = NAN;
    return;
  }
  double sum = 0;
  for (double x : v) sum += x;
  m->mean = sum / static_cast<double>(v.size());
  double ss = 0;
  for (double x : v) ss += (x - m->mean) * (x - m->mean);
  m->std = v.size() > 1 ? std::sqrt(ss / static_cast<double>(v.size() - 1)) : 0;
  m->min = *std::min_element(v.begin(), v.end());
  m->max = *std::max_element(v.begin(), v.end());
  m->median = MedianInPlace(&v);
  std::vector<double> dev;
  for (double x : v) dev.push_back(std::fabs(x - m->median));
  std::vector<double> sorted_dev = dev;
  m->mad = MedianInPlace(&sorted_dev);
  // Too few values for the MAD to be a scale (FleetOptions::outlier_min_units).
  if (m->n < options.outlier_min_units) return;
  m->outliers_evaluated = true;
  m->z_threshold =
      options.outlier_z > 0
          ? options.outlier_z
          : RobustZThreshold(m->n, options.outlier_alpha / std::max(metrics_scored, 1));
  // z = (x - median) / scale, scale = MAD / 0.6745 (consistent with σ for
  // normal data); fallback: mean absolute deviation x 1.2533 (also
  // σ-consistent). A spread below 1e-9 of the median is round-off of
  // identical values (e.g. a ratio of coefficients), not a distribution.
  const double floor = 1e-9 * std::fabs(m->median);
  double scale = m->mad / 0.6745;
  if (!(scale > floor)) {
    double mean_ad = 0;
    for (double d : dev) mean_ad += d;
    mean_ad /= static_cast<double>(dev.size());
    scale = 1.2533 * mean_ad;
  }
  if (!(scale > floor)) {
    for (size_t i = 0; i < m->values.size(); ++i) {
      if (std::isfinite(m->values[i])) m->z[i] = 0;
    }
    return;
  }
  for (size_t i = 0; i < m->values.size(); ++i) {
    if (!std::isfinite(m->values[i])) continue;
    m->z[i] = (m->values[i] - m->median) / scale;
    if (std::fabs(m->z[i]) > m->z_threshold) m->outliers.push_back(static_cast<int>(i));
  }
}

std::string FleetSummary::BriefReport() const {
  std::string s = "fleet: " + std::to_string(units) + " units, " + std::to_string(passed) +
                  " pass, " + std::to_string(failed) + " fail";
  if (units > 0) {
    s += " (yield " + FormatFixed(100.0 * passed / units, 1) + " %)";
  }
  if (units < outlier_min_units) {
    s += ", no outlier flags (robust z needs >= " + std::to_string(outlier_min_units) + " units)";
  } else {
    s += ", " + std::to_string(outliers.size()) + " outlier flags";
  }
  if (!warnings.empty()) s += ", " + std::to_string(warnings.size()) + " warnings";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", seconds);
  s += ", " + std::to_string(files.size()) + " files in " + buf + " s";
  return s;
}

namespace {

// What every section of the summary is made from: the limits, each unit's
// checks and verdict, and the metrics across the units.
struct FleetData {
  std::optional<SensorProfile> profile;
  Limits limits;
  std::vector<std::vector<Check>> checks;  // per unit, input order
  std::vector<bool> pass;                  // per unit
  std::vector<std::string> ids;            // unit ids
  std::vector<MetricSpec> specs;
  std::vector<int> outlier_count;  // outlier flags per unit
  int metrics_scored = 0;          // metrics of >= outlier_min_units units
};

// Throws kInput for a unit given twice, output units that differ from the
// first unit's, or a fit of another unit.
void CheckUnits(const std::vector<FleetUnit>& units) {
  std::map<std::string, size_t> by_id;
  for (size_t i = 0; i < units.size(); ++i) {
    const auto [it, fresh] = by_id.emplace(units[i].model.unit_id, i);
    if (!fresh) {
      ThrowInput({units[i].model_path, 0, 0},
                 "unit '" + units[i].model.unit_id + "' appears twice (also in " +
                     units[it->second].model_path + ")",
                 "pass each unit's model once");
    }
    for (int s = 0; s < 2; ++s) {
      if (units[i].model.units[s] != units[0].model.units[s]) {
        ThrowInput({units[i].model_path, 0, 0},
                   "output units differ from " + units[0].model_path + " ('" +
                       units[i].model.units[s] + "' vs '" + units[0].model.units[s] + "')",
                   "summarise units of one kind together");
      }
    }
    if (units[i].fit && units[i].fit->unit_id != units[i].model.unit_id) {
      ThrowInput({units[i].fit_path, 0, 0},
                 "fit is for unit '" + units[i].fit->unit_id + "', its model for '" +
                     units[i].model.unit_id + "'",
                 "pair each fit with its unit's model");
    }
  }
}

// The profile, the limits (the file, else the profile's defaults, else the
// class's) and the profile's nominal zero output for the quantities.
void LoadFleetLimits(const FleetOptions& options, FleetData* d, QuantityOptions* qopt) {
  if (!options.sensor_profile.empty()) {
    const std::string dir =
        options.profiles_dir.empty() ? DefaultProfilesDir() : options.profiles_dir;
    d->profile = LoadProfile(options.sensor_profile, dir);
  }
  if (!options.limits_path.empty()) {
    d->limits = ReadLimits(options.limits_path);
  } else if (d->profile) {
    // By the profile's name: options.sensor_profile may be a path.
    d->limits = DefaultLimits(d->profile->name, &*d->profile);
  } else {
    d->limits = DefaultLimitsForClass(options.sensor_class);
  }
  qopt->reference_rate_dps = options.reference_rate_dps;
  if (d->profile) {
    for (Sensor s : kSensors)
      qopt->zero_counts[static_cast<int>(s)] = d->profile->Channel(s).zero_counts;
  }
}

// Each unit's quantities, checks and verdict; counts and warnings go to the
// summary.
std::vector<UnitQuantities> EvaluateUnits(const std::vector<FleetUnit>& units,
                                          const QuantityOptions& qopt, FleetData* d,
                                          FleetSummary* summary) {
  std::vector<UnitQuantities> q;
  for (const FleetUnit& u : units) {
    q.push_back(ComputeQuantities(u.model, u.fit ? &*u.fit : nullptr, nullptr, qopt));
    d->checks.push_back(EvaluateLimits(d->limits, q.back()));
    d->pass.push_back(Passed(d->checks.back()));
    d->ids.push_back(u.model.unit_id);
    summary->units_with_fit += u.fit.has_value();
    if (!u.fit)
      summary->warnings.push_back("unit '" + u.model.unit_id +
                                  "' has no fit: fit-based checks not evaluated");
  }
  for (bool p : d->pass) (p ? summary->passed : summary->failed) += 1;
  return q;
}

// One metric per sensor, parameter and axis (and the residuals when a unit
// has a fit), with its statistics; then the outlier flags per unit.
void AddMetrics(const FleetOptions& options, const std::vector<UnitQuantities>& q, FleetData* d,
                FleetSummary* summary) {
  auto add = [&](Sensor s, const std::string& group, const std::string& name,
                 const std::string& unit, double limit, auto&& get) {
    MetricSpec m;
    m.metric.sensor = SensorName(s);
    m.metric.group = group;
    m.metric.name = name;
    m.metric.unit = unit;
    m.limit = limit;
    for (const UnitQuantities& uq : q)
      m.metric.values.push_back(get(uq.sensor[static_cast<int>(s)]));
    d->specs.push_back(std::move(m));
  };
  for (Sensor s : kSensors) {
    const SensorQuantities& s0 = q[0].sensor[static_cast<int>(s)];
    const SensorLimits& sl = d->limits.sensor[static_cast<int>(s)];
    for (int a = 0; a < 3; ++a) {
      add(s, "sensitivity", std::string("k_") + kAxes[a], s0.sensitivity_unit, NAN,
          [a](const SensorQuantities& x) { return x.sensitivity[a].value; });
    }
    for (int a = 0; a < 3; ++a) {
      add(s, "sensitivity tempco", std::string("dk_") + kAxes[a] + "/dT", "ppm/°C", NAN,
          [a](const SensorQuantities& x) { return x.sensitivity_slope_ppm[a].value; });
    }
    for (int a = 0; a < 3; ++a) {
      add(s, "bias", std::string("b_") + kAxes[a], s0.bias_unit, sl.bias_max,
          [a](const SensorQuantities& x) { return x.bias[a].value; });
    }
    for (int a = 0; a < 3; ++a) {
      add(s, "bias tempco", std::string("db_") + kAxes[a] + "/dT", s0.bias_tempco_unit, NAN,
          [a](const SensorQuantities& x) { return x.bias_slope[a].value; });
    }
    for (int j = 0; j < 6; ++j) {
      add(s, "misalignment", kAlpha[j], "mrad", sl.misalignment_max_mrad,
          [j](const SensorQuantities& x) { return x.alpha_mrad[j].value; });
    }
    for (int j = 0; j < 6; ++j) {
      add(s, "misalignment tempco", std::string("d") + kAlpha[j] + "/dT", "µrad/°C", NAN,
          [j](const SensorQuantities& x) { return x.alpha_slope_urad[j].value; });
    }
    if (summary->units_with_fit > 0) {
      add(s, "residuals", "test RMS (worst plateau)", s0.error_unit, sl.residual_rms_max,
          [](const SensorQuantities& x) {
            return x.rms_unit.empty() || x.rms_unit == x.error_unit ? x.rms_test_worst : NAN;
          });
      add(s, "residuals", "compensated error (worst)", s0.error_unit, sl.compensated_error_max,
          [](const SensorQuantities& x) { return x.error_compensated_worst; });
    }
  }
  // z*(n) splits the page's false-flag probability over the metrics scored.
  for (const MetricSpec& m : d->specs) {
    const auto n = std::count_if(m.metric.values.begin(), m.metric.values.end(),
                                 [](double v) { return std::isfinite(v); });
    d->metrics_scored += n >= options.outlier_min_units ? 1 : 0;
  }
  for (MetricSpec& m : d->specs) ComputeFleetStatistics(options, d->metrics_scored, &m.metric);
  d->outlier_count.assign(d->ids.size(), 0);
  for (const MetricSpec& m : d->specs) {
    for (int k : m.metric.outliers) {
      ++d->outlier_count[static_cast<size_t>(k)];
      summary->outliers.push_back(
          d->ids[static_cast<size_t>(k)] + ": " + m.metric.sensor + " " + m.metric.name +
          " (z = " + FormatFixed(m.metric.z[static_cast<size_t>(k)], 1) + ")");
    }
  }
}

// One strip-plot figure per sensor and parameter group: the values at T_ref
// beside their slopes, or one panel per residual metric.
void AddFigures(const FleetOptions& options, const FleetData& d, Document* doc) {
  const double width_pt = options.plot_width_in * 72;
  struct Group {
    const char* file_suffix;
    const char* title;
    const char* value_group;
    const char* tempco_group;
  };
  const Group groups[] = {{"sensitivity", "sensitivity", "sensitivity", "sensitivity tempco"},
                          {"bias", "bias", "bias", "bias tempco"},
                          {"misalignment", "misalignment", "misalignment", "misalignment tempco"},
                          {"residuals", "residuals after calibration", "residuals", nullptr}};
  auto labels = [](const std::vector<const MetricSpec*>& v) {
    std::vector<std::string> l;
    for (const MetricSpec* m : v) l.push_back(m->metric.name);
    return l;
  };
  for (Sensor s : kSensors) {
    const std::string sensor_title = s == Sensor::kAccel ? "Accelerometer " : "Gyroscope ";
    for (const Group& g : groups) {
      std::vector<const MetricSpec*> left, right;
      for (const MetricSpec& m : d.specs) {
        if (m.metric.sensor != SensorName(s)) continue;
        if (m.metric.group == g.value_group) left.push_back(&m);
        if (g.tempco_group && m.metric.group == g.tempco_group) right.push_back(&m);
      }
      if (left.empty()) continue;
      NamedFigure nf;
      nf.file = std::string("fleet_") + SensorName(s) + "_" + g.file_suffix + ".png";
      nf.width_pt = width_pt;
      nf.height_pt = width_pt * 0.42;
      const bool residuals = g.tempco_group == nullptr;
      nf.figure = Figure(1, residuals ? static_cast<int>(left.size()) : 2);
      nf.figure.SetTitle(sensor_title + g.title + " across the fleet");
      nf.figure.SetSharedLegend(true);
      if (residuals) {
        for (size_t i = 0; i < left.size(); ++i) {
          Axes& ax = nf.figure.At(0, static_cast<int>(i));
          ax.SetTitle(left[i]->metric.name);
          ax.SetYLabel("[" + left[i]->metric.unit + "]");
          StripPanel(ax, {left[i]}, {""}, d.pass, d.ids);
        }
      } else {
        Axes& a = nf.figure.At(0, 0);
        a.SetTitle(std::string(g.title) + " at T_ref");
        a.SetYLabel(std::string(g.title) + " [" + left[0]->metric.unit + "]");
        StripPanel(a, left, labels(left), d.pass, d.ids);
        Axes& b = nf.figure.At(0, 1);
        b.SetTitle("slope d/dT at T_ref");
        b.SetYLabel("[" + right[0]->metric.unit + "]");
        StripPanel(b, right, labels(right), d.pass, d.ids);
      }
      nf.caption = sensor_title + g.title +
                   ": one point per unit (blue: pass, red: fail; horizontal jitter only), fleet "
                   "mean ± 1σ, limits (dash-dot) and outliers (ringed, labelled).";
      doc->figures.push_back(std::move(nf));
    }
  }
}

// Units, verdicts, failed checks, outlier flags and links to their reports,
// relative to out_dir; a link only where the file exists, so every link
// resolves.
Table UnitsTable(const FleetOptions& options, const std::vector<FleetUnit>& units,
                 const FleetData& d, const std::string& out_dir) {
  const fs::path out_abs = fs::absolute(fs::path(out_dir)).lexically_normal();
  const fs::path out_base = out_abs.filename().empty() ? out_abs.parent_path() : out_abs;
  Table t;
  t.title = "Units and their reports";
  t.header = {"Unit", "Verdict", "Failed checks", "Outlier flags", "Report", "Datasheet", "Model"};
  for (size_t i = 0; i < units.size(); ++i) {
    std::string failed;
    for (const Check& c : d.checks[i]) {
      if (c.status == CheckStatus::kFail)
        failed += (failed.empty() ? "" : "; ") + c.sensor + " " + c.name;
    }
    const std::string model_dir = fs::path(units[i].model_path).parent_path().string();
    std::string folder = Substitute(options.report_pattern, "{unit}", d.ids[i]);
    folder = Substitute(folder, "{model_dir}", model_dir.empty() ? "." : model_dir);
    const fs::path folder_abs = fs::absolute(fs::path(folder)).lexically_normal();
    const std::string rel = folder_abs.lexically_relative(out_base).string();
    auto link = [&](const std::string& file) {
      if (!fs::exists(folder_abs / file)) return C("not found", CellClass::kMuted);
      return C(file, CellClass::kNormal, (rel.empty() ? std::string(".") : rel) + "/" + file);
    };
    const bool pass = d.pass[i];
    const int flags = d.outlier_count[i];
    const bool small_fleet = static_cast<int>(units.size()) < options.outlier_min_units;
    t.rows.push_back(
        {C(d.ids[i], CellClass::kStrong),
         C(pass ? "PASS" : "FAIL", pass ? CellClass::kPass : CellClass::kFail),
         C(failed.empty() ? "–" : failed, failed.empty() ? CellClass::kMuted : CellClass::kNormal),
         small_fleet ? C("n/a", CellClass::kMuted)
                     : C(std::to_string(flags), flags ? CellClass::kFail : CellClass::kMuted),
         link("index.html"), link("datasheet.pdf"), C(units[i].model_path)});
  }
  t.note = "Links are relative to this folder (report folder pattern '" + options.report_pattern +
           "'). Limits: " + d.limits.name + " — " + d.limits.source + ".";
  return t;
}

// Pass / fail / not evaluated per check, in the order the checks appear.
Table YieldTable(const FleetData& d) {
  std::map<std::string, std::array<int, 3>> per_check;  // name -> pass, fail, n/a
  std::vector<std::string> order;
  for (const auto& cs : d.checks) {
    for (const Check& c : cs) {
      const std::string key = c.sensor + ": " + c.name;
      if (!per_check.count(key)) order.push_back(key);
      per_check[key][c.status == CheckStatus::kPass ? 0 : c.status == CheckStatus::kFail ? 1 : 2]++;
    }
  }
  Table t;
  t.title = "Yield per check";
  t.header = {"Check", "Pass", "Fail", "n/a", "Yield"};
  for (const std::string& k : order) {
    const auto& v = per_check[k];
    const int evaluated = v[0] + v[1];
    t.rows.push_back({C(k), C(std::to_string(v[0])),
                      C(std::to_string(v[1]), v[1] ? CellClass::kFail : CellClass::kNormal),
                      C(std::to_string(v[2]), CellClass::kMuted),
                      C(evaluated ? FormatFixed(100.0 * v[0] / evaluated, 1) + " %" : "n/a")});
  }
  return t;
}

// The statistics of every metric and the units it flags.
Table StatisticsTable(const FleetOptions& options, const FleetData& d) {
  Table t;
  t.title = "Per parameter across the fleet";
  t.header = {"Sensor", "Metric", "Unit", "n", "Mean", "Std", "Min", "Max", "Median", "Outliers"};
  for (const MetricSpec& spec : d.specs) {
    const FleetMetric& m = spec.metric;
    std::string out;
    for (int k : m.outliers) {
      out += (out.empty() ? "" : ", ") + d.ids[static_cast<size_t>(k)] +
             " (z = " + FormatFixed(m.z[static_cast<size_t>(k)], 1) + ")";
    }
    if (m.n > 0 && !m.outliers_evaluated)
      out = "n/a (n < " + std::to_string(options.outlier_min_units) + ")";
    t.rows.push_back(
        {C(m.sensor), C(m.name, CellClass::kStrong), C(m.unit), C(std::to_string(m.n)),
         C(Num(m.mean)), C(Num(m.std)), C(Num(m.min)), C(Num(m.max)), C(Num(m.median)),
         C(out.empty() ? "–" : out, m.outliers.empty() ? CellClass::kMuted : CellClass::kFail)});
  }
  t.note =
      "Std: sample standard deviation. Outliers: robust z-score 0.6745 (x − median) / MAD "
      "above the threshold stated at the top, for metrics of at least " +
      std::to_string(options.outlier_min_units) +
      " units: the MAD of fewer values rests on a few gaps between units and flags clean "
      "units routinely, so those are judged against the limits only.";
  return t;
}

// fleet.csv: one row per unit, its verdict, model and every metric.
std::string FleetCsv(const std::vector<FleetUnit>& units, const FleetData& d) {
  std::string csv = "unit_id,verdict,model";
  for (const MetricSpec& m : d.specs) {
    std::string col = m.metric.sensor + "." + m.metric.name + " [" + m.metric.unit + "]";
    // Quote: names contain '/' and units non-ASCII; no commas or quotes occur.
    csv += ",\"" + col + "\"";
  }
  csv += "\n";
  auto csv_field = [](const std::string& s) {
    std::string q = "\"";
    for (char c : s) {
      if (c == '"') q += '"';
      q += c;
    }
    return q + "\"";
  };
  for (size_t i = 0; i < units.size(); ++i) {
    csv += csv_field(d.ids[i]) + "," + (d.pass[i] ? "PASS" : "FAIL") + "," +
           csv_field(units[i].model_path);
    for (const MetricSpec& m : d.specs) {
      const double v = m.metric.values[i];
      csv += "," + (std::isfinite(v) ? FormatDouble(v) : std::string());
    }
    csv += "\n";
  }
  return csv;
}

// The outlier rule as the page states it, for a fleet of `units`.
std::string OutlierRule(const FleetOptions& options, const FleetData& d, int units) {
  const std::string min_units = std::to_string(options.outlier_min_units);
  if (units < options.outlier_min_units) {
    return "no outlier flags: the robust z needs ≥ " + min_units + " units, these " +
           std::to_string(units) + " are judged against the limits only";
  }
  if (options.outlier_z > 0) {
    return "outliers: |robust z| > " + FormatCompact(options.outlier_z, 3) +
           " (fixed, no false-flag control) for metrics of ≥ " + min_units + " units";
  }
  std::map<int, double, std::greater<>> threshold;  // by n
  for (const MetricSpec& m : d.specs) {
    if (m.metric.outliers_evaluated) threshold[m.metric.n] = m.metric.z_threshold;
  }
  if (threshold.empty())
    return "no outlier flags: no metric has values of ≥ " + min_units + " units";
  std::string list;
  for (const auto& [n, z] : threshold)
    list += (list.empty() ? "" : ", ") + FormatFixed(z, 1) + " for n = " + std::to_string(n);
  return "outliers: a unit is flagged when its |robust z| exceeds z*(n) = " + list +
         ", the level at which n clean units get any flag on the " +
         std::to_string(d.metrics_scored) + " metrics scored (those of ≥ " + min_units +
         " units) with probability ≤ " + FormatCompact(options.outlier_alpha, 3);
}

// The figures, index.html, fleet.pdf and fleet.csv into a staging folder
// beside out_dir, swapped into place at the end.
void WriteFleetFiles(const FleetOptions& options, const Document& doc, const std::string& csv,
                     const std::string& out_dir, FleetSummary* summary) {
  StagingDirectory staging(out_dir);
  std::vector<std::string> sources;
  for (const NamedFigure& f : doc.figures) {
    WriteFileAtomic(
        staging.File(f.file),
        EncodePng(Rasterize(f.figure, f.width_pt, f.height_pt, options.dpi), options.dpi));
    summary->files.push_back(f.file);
    sources.push_back(f.file);
  }
  // Links to unit reports go through "..": the staging folder sits beside
  // out_dir, so relative links are the same from both.
  WriteFileAtomic(staging.File("index.html"), RenderHtml(doc, sources));
  summary->files.push_back("index.html");
  if (options.write_pdf) {
    WriteFileAtomic(staging.File("fleet.pdf"), RenderPdf(doc, PdfOptions{}));
    summary->files.push_back("fleet.pdf");
  }
  if (options.write_csv) {
    WriteFileAtomic(staging.File("fleet.csv"), csv);
    summary->files.push_back("fleet.csv");
  }
  staging.Commit();
  std::sort(summary->files.begin(), summary->files.end());
}

}  // namespace

FleetSummary WriteFleetReport(const FleetOptions& options, const std::vector<FleetUnit>& units,
                              const std::string& out_dir) {
  const auto t_start = std::chrono::steady_clock::now();
  if (units.empty())
    throw Error(ErrorKind::kUsage, "no units", "pass one or more model.json files");
  if (options.outlier_min_units < 1) {
    throw Error(ErrorKind::kUsage, "FleetOptions::outlier_min_units must be >= 1, not " +
                                       std::to_string(options.outlier_min_units));
  }
  if (!(options.outlier_alpha > 0 && options.outlier_alpha <= 0.5) || !(options.outlier_z >= 0)) {
    throw Error(ErrorKind::kUsage,
                "FleetOptions: outlier_alpha must be in (0, 0.5] and outlier_z >= 0, not " +
                    FormatCompact(options.outlier_alpha, 3) + " and " +
                    FormatCompact(options.outlier_z, 3));
  }
  FleetSummary summary;
  summary.units = static_cast<int>(units.size());
  summary.outlier_min_units = options.outlier_min_units;
  CheckUnits(units);
  FleetData d;
  QuantityOptions qopt;
  LoadFleetLimits(options, &d, &qopt);
  AddMetrics(options, EvaluateUnits(units, qopt, &d, &summary), &d, &summary);

  Document doc;
  doc.title = "Fleet summary: " + std::to_string(units.size()) + " units";
  doc.subtitle = "Yield " + FormatFixed(100.0 * summary.passed / summary.units, 1) + " % (" +
                 std::to_string(summary.passed) + " pass, " + std::to_string(summary.failed) +
                 " fail) against " + d.limits.name +
                 (d.profile ? " · sensor profile " + d.profile->Identity() : "") + " · " +
                 OutlierRule(options, d, summary.units);
  doc.has_verdict = false;
  doc.warnings = summary.warnings;
  if (options.write_pdf) doc.links.push_back({"Fleet summary (PDF)", "fleet.pdf"});
  if (options.write_csv) doc.links.push_back({"Per-unit values (CSV)", "fleet.csv"});
  doc.footer = "chambercal fleet summary · " + std::to_string(units.size()) +
               " units · limits: " + d.limits.name;
  AddFigures(options, d, &doc);
  doc.blocks.push_back(Heading("Units"));
  doc.blocks.push_back(TableBlock(UnitsTable(options, units, d, out_dir)));
  doc.blocks.push_back(TableBlock(YieldTable(d)));
  doc.blocks.push_back(Heading("Distributions"));
  for (size_t i = 0; i < doc.figures.size(); ++i)
    doc.blocks.push_back(FigureBlock(static_cast<int>(i)));
  doc.blocks.push_back(Heading("Statistics"));
  doc.blocks.push_back(TableBlock(StatisticsTable(options, d)));

  WriteFleetFiles(options, doc, FleetCsv(units, d), out_dir, &summary);
  summary.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return summary;
}

}  // namespace chambercal::report
