#include "report/figures.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "report/text.h"

namespace chambercal::report {
namespace {

const char* SensorTitle(Sensor s) { return s == Sensor::kAccel ? "Accelerometer" : "Gyroscope"; }
const char* SensorLower(Sensor s) { return s == Sensor::kAccel ? "accelerometer" : "gyroscope"; }

std::string Temp(double t) { return FormatFixed(t, 1) + " °C"; }

Style ModelStyle() {
  Style s;
  s.color = NeutralColor();
  s.marker = MarkerShape::kNone;
  s.line_width_pt = 1.4;
  return s;
}

Color BandColor() { return {0.45, 0.45, 0.45, 0.28}; }

// Style of a per-plateau fit by sweep direction: distinct colour, marker and
// fill so that heating and cooling separate in grey print too.
Style DirectionStyle(PlateauDirection direction) {
  Style s;
  s.marker_size_pt = 5;
  if (direction == PlateauDirection::kHeating) {
    s.color = PaletteColor(1);
    s.marker = MarkerShape::kCircle;
  } else if (direction == PlateauDirection::kCooling) {
    s.color = PaletteColor(0);
    s.marker = MarkerShape::kSquare;
    s.filled = false;
  } else {
    s.color = PaletteColor(2);
    s.marker = MarkerShape::kDiamond;
  }
  return s;
}

Style NotConvergedStyle() {
  Style s;
  s.color = FailColor();
  s.marker = MarkerShape::kCross;
  s.marker_size_pt = 7;
  s.line_width_pt = 1.6;
  return s;
}

// Time axis unit for a duration.
void TimeUnit(double duration_s, double* scale, std::string* label) {
  if (duration_s > 3 * 3600) {
    *scale = 1.0 / 3600;
    *label = "time [h]";
  } else if (duration_s > 3 * 60) {
    *scale = 1.0 / 60;
    *label = "time [min]";
  } else {
    *scale = 1;
    *label = "time [s]";
  }
}

bool PlateauConverged(const FitArtifact* fit, int plateau) {
  if (fit == nullptr) return true;
  for (const PlateauFit& p : fit->plateaus) {
    if (p.plateau == plateau) return p.sensor[0].converged && p.sensor[1].converged;
  }
  return true;
}

// Display value of parameter i of a sensor given the full parameter vector
// (needed for k when converting b), relative to k_ref for sensitivities.
double ParamDisplay(Sensor s, int i, const ParamVector& theta, double k_ref,
                    const Eigen::Vector3d& zero_counts) {
  if (i >= kKx && i <= kKz) return (theta[i] / k_ref - 1) * 1e6;
  if (i >= kBx && i <= kBz) {
    return OutputToDisplay(s, theta[i] - zero_counts[i - kBx], theta[i - kBx + kKx]);
  }
  return theta[i] * 1e3;
}
double ParamSigmaDisplay(Sensor s, int i, double sigma, const ParamVector& theta, double k_ref) {
  if (i >= kKx && i <= kKz) return sigma / std::fabs(k_ref) * 1e6;
  if (i >= kBx && i <= kBz) return std::fabs(OutputToDisplay(s, sigma, theta[i - kBx + kKx]));
  return sigma * 1e3;
}

}  // namespace

// ---------------------------------------------------------------- (a)
NamedFigure TemperatureProfileFigure(const PlateausArtifact& pa, const FitArtifact* fit,
                                     double width_pt) {
  NamedFigure nf;
  nf.file = "temperature_profile.png";
  nf.caption =
      "Sensor temperature over the sweep. Shaded: plateaus (red: a fit did not converge); "
      "thick segments: settled pose runs at their mean temperature.";
  nf.width_pt = width_pt;
  nf.height_pt = width_pt * 0.42;
  nf.figure = Figure(1, 1);
  nf.figure.SetTitle("Temperature profile");
  nf.figure.SetSharedLegend(true);
  Axes& ax = nf.figure.At(0, 0);

  double duration = pa.summary.duration_s;
  if (!pa.trace_t_s.empty())
    duration = std::max(duration, pa.trace_t_s.back() - pa.trace_t_s.front());
  for (const Plateau& p : pa.plateaus) duration = std::max(duration, p.t_end_s);
  double scale;
  std::string xlabel;
  TimeUnit(duration, &scale, &xlabel);
  ax.SetXLabel(xlabel);
  ax.SetYLabel("temperature [°C]");

  Color ok = HexColor("#56B4E9", 0.22), bad = HexColor("#C62828", 0.22);
  bool any_bad = false, any_ok = false;
  for (const Plateau& p : pa.plateaus) {
    const bool conv = PlateauConverged(fit, p.index);
    std::string label;
    if (conv && !any_ok) label = "plateau";
    if (!conv && !any_bad) label = "plateau, fit not converged";
    any_ok = any_ok || conv;
    any_bad = any_bad || !conv;
    ax.VSpan(p.t_start_s * scale, p.t_end_s * scale, conv ? ok : bad, label);
    ax.Annotate((p.t_start_s + p.t_end_s) / 2 * scale, 0.95, "P" + std::to_string(p.index), true,
                p.t_start_s * scale, p.t_end_s * scale);
  }
  std::vector<double> tx, ty;
  for (size_t i = 0; i < pa.trace_t_s.size() && i < pa.trace_temp_c.size(); ++i) {
    tx.push_back(pa.trace_t_s[i] * scale);
    ty.push_back(pa.trace_temp_c[i]);
  }
  Style trace;
  trace.color = NeutralColor();
  trace.marker = MarkerShape::kNone;
  trace.line_width_pt = 1.0;
  if (!tx.empty()) ax.Line(tx, ty, trace, "sensor temperature");

  std::vector<double> px, py;
  for (const Plateau& p : pa.plateaus) {
    for (const PoseStats& s : p.poses) {
      px.insert(px.end(), {s.t_start_s * scale, s.t_end_s * scale, NAN});
      py.insert(py.end(), {s.temp_c, s.temp_c, NAN});
    }
  }
  Style runs;
  runs.color = PaletteColor(1);
  runs.marker = MarkerShape::kNone;
  runs.line_width_pt = 3.2;
  if (!px.empty()) ax.Line(px, py, runs, "settled pose run");
  if (tx.empty() && px.empty()) ax.SetNote("no temperature trace in plateaus.json");
  // Headroom above the data for the plateau labels.
  double lo = INFINITY, hi = -INFINITY;
  for (double v : ty) lo = std::min(lo, v), hi = std::max(hi, v);
  for (double v : py) {
    if (std::isfinite(v)) lo = std::min(lo, v), hi = std::max(hi, v);
  }
  if (hi > lo) ax.SetYLimits(lo - 0.06 * (hi - lo), hi + 0.16 * (hi - lo));
  return nf;
}

// ---------------------------------------------------------------- (b)
NamedFigure ParameterFigure(Sensor sensor, ParamGroup group, const FitArtifact& fit,
                            const ThermalModel& model, const Eigen::Vector3d& zero_counts,
                            double width_pt) {
  const int si = static_cast<int>(sensor);
  const std::string sn = SensorName(sensor);
  NamedFigure nf;
  nf.width_pt = width_pt;
  int first = 0, count = 3, rows = 1;
  std::string ylabel, what;
  const std::string tref = Temp(model.t_ref_c);
  switch (group) {
    case ParamGroup::kSensitivity:
      first = kKx;
      nf.file = sn + "_sensitivity.png";
      what = "sensitivity";
      ylabel = "k / k(T_ref) − 1 [ppm]";
      break;
    case ParamGroup::kBias:
      first = kBx;
      nf.file = sn + "_bias.png";
      what = "bias";
      ylabel = sensor == Sensor::kAccel ? "bias [mg]" : "bias [°/s]";
      break;
    case ParamGroup::kMisalignment:
      first = kAlphaXY;
      count = 6;
      rows = 2;
      nf.file = sn + "_misalignment.png";
      what = "misalignment";
      ylabel = "angle [mrad]";
      break;
  }
  nf.height_pt = width_pt * (rows == 1 ? 0.40 : 0.72);
  nf.caption =
      std::string(SensorTitle(sensor)) + " " + what +
      " against temperature: per-plateau fits with ±1σ error bars and the thermal model "
      "with its ±1σ band" +
      (group == ParamGroup::kSensitivity ? " (relative to k at T_ref = " + tref + ")" : "") + ".";
  nf.figure = Figure(rows, 3);
  nf.figure.SetTitle(std::string(SensorTitle(sensor)) + " " + what + " vs temperature");
  nf.figure.SetSharedLegend(true);

  // Temperature range: model validity and all plateaus.
  double t0 = model.t_min_c, t1 = model.t_max_c;
  for (const PlateauFit& p : fit.plateaus) {
    t0 = std::min(t0, p.temp_c);
    t1 = std::max(t1, p.temp_c);
  }
  if (!(t1 > t0)) {
    t0 -= 1;
    t1 += 1;
  }
  const auto& poly = model.params[si];

  for (int n = 0; n < count; ++n) {
    const int i = first + n;
    Axes& ax = nf.figure.At(n / 3, n % 3);
    ax.SetTitle(std::string(ParamNames()[i]) + "  (order " + std::to_string(poly[i].order) + ")");
    if (n % 3 == 0) ax.SetYLabel(ylabel);
    if (n / 3 == rows - 1) ax.SetXLabel("temperature [°C]");

    const double k_ref = poly[i >= kKx && i <= kKz ? i : kKx].Evaluate(0);
    const int kidx = i >= kBx && i <= kBz ? i - kBx + kKx : -1;
    // Model curve and band; dashed outside the validity range.
    std::vector<double> mx, my, mlo, mhi, ex, ey;
    const int samples = 81;
    for (int j = 0; j < samples; ++j) {
      const double t = t0 + (t1 - t0) * j / (samples - 1);
      const double dt = t - model.t_ref_c;
      ParamVector theta = ParamVector::Zero();
      theta[i] = poly[i].Evaluate(dt);
      if (kidx >= 0) theta[kidx] = poly[kidx].Evaluate(dt);
      const double v = ParamDisplay(sensor, i, theta, k_ref, zero_counts);
      const double sd = ParamSigmaDisplay(sensor, i, poly[i].StdDev(dt), theta, k_ref);
      const bool inside = t >= model.t_min_c - 1e-9 && t <= model.t_max_c + 1e-9;
      if (inside) {
        mx.push_back(t);
        my.push_back(v);
        mlo.push_back(v - sd);
        mhi.push_back(v + sd);
      }
      ex.push_back(t);
      ey.push_back(inside ? NAN : v);
    }
    ax.Band(mx, mlo, mhi, BandColor(), "thermal model ±1σ");
    ax.Line(mx, my, ModelStyle(), "thermal model");
    bool extrapolated = false;
    for (double v : ey) extrapolated = extrapolated || std::isfinite(v);
    if (extrapolated) {
      Style dashed = ModelStyle();
      dashed.dash = DashPattern::kDashed;
      ax.Line(ex, ey, dashed, "model, extrapolated");
    }

    // Per-plateau fits by direction.
    // x, y, err; in the enum's order: first, heating, cooling.
    std::map<PlateauDirection, std::array<std::vector<double>, 3>> by_dir;
    std::vector<double> bx, by;
    for (const PlateauFit& p : fit.plateaus) {
      const SensorFit& f = p.sensor[si];
      const double v = ParamDisplay(sensor, i, f.params, k_ref, zero_counts);
      const double sd = ParamSigmaDisplay(sensor, i, std::sqrt(std::max(0.0, f.covariance(i, i))),
                                          f.params, k_ref);
      if (!f.converged) {
        bx.push_back(p.temp_c);
        by.push_back(std::isfinite(v) ? v : 0.0);
        continue;
      }
      auto& d = by_dir[p.direction];
      d[0].push_back(p.temp_c);
      d[1].push_back(v);
      d[2].push_back(sd);
    }
    for (const auto& [dir, d] : by_dir) {
      ax.ErrorBars(d[0], d[1], d[2], DirectionStyle(dir),
                   std::string("fit ±1σ, ") + PlateauDirectionName(dir));
    }
    if (!bx.empty()) ax.Markers(bx, by, NotConvergedStyle(), "fit did not converge", false, true);
  }
  return nf;
}

// ---------------------------------------------------------------- (c)
NamedFigure ResidualFigure(const FitArtifact& fit, const UnitQuantities& q, double width_pt) {
  NamedFigure nf;
  nf.file = "residuals.png";
  nf.caption =
      "Residuals. Top: per pose, RMS over the converged plateaus of the residual magnitude; "
      "bottom: per-plateau RMS. Filled: training poses, hollow: test poses; blue: after "
      "calibration (per-plateau fit), red: before (nominal parameters).";
  nf.width_pt = width_pt;
  nf.height_pt = width_pt * 0.72;
  nf.figure = Figure(2, 2);
  nf.figure.SetTitle("Residuals before and after calibration");
  nf.figure.SetSharedLegend(true);

  struct Series {
    const char* label;
    bool after, train;
  };
  const Series kSeries[] = {{"after, train", true, true},
                            {"after, test", true, false},
                            {"before, train", false, true},
                            {"before, test", false, false}};
  auto style = [](bool after, bool train) {
    Style s;
    s.color = after ? PaletteColor(0) : PaletteColor(1);
    s.marker = after ? (train ? MarkerShape::kCircle : MarkerShape::kSquare)
                     : (train ? MarkerShape::kTriangleUp : MarkerShape::kDiamond);
    s.filled = train;
    s.dash = after ? DashPattern::kSolid : DashPattern::kDashed;
    s.marker_size_pt = 5;
    return s;
  };

  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const SensorQuantities& sq = q.sensor[si];
    const std::string pose_unit = sq.error_unit;
    const std::string unit = "[" + pose_unit + "]";
    // Per pose: accumulate squared norms over converged plateaus (pose
    // residuals only; reference-free motion residuals are angles).
    std::map<int, std::array<double, 2>> sum;  // pose -> (after, before) sum of squares
    std::map<int, int> n;
    std::map<int, bool> is_train, is_outlier;
    for (const PlateauFit& p : fit.plateaus) {
      const SensorFit& f = p.sensor[si];
      if (!f.converged) continue;
      for (const PoseResidual& r : f.residuals) {
        if (r.kind != "pose") continue;
        const bool own = !r.unit.empty();
        if (own && ResidualUnitLabel(r.unit) != pose_unit) continue;
        const double a = own ? r.residual.norm() : SiToDisplay(s, r.residual_si.norm());
        const double b = own ? r.raw_residual.norm() : SiToDisplay(s, r.raw_residual_si.norm());
        sum[r.pose][0] += a * a;
        sum[r.pose][1] += b * b;
        ++n[r.pose];
        is_train[r.pose] = r.train;
        is_outlier[r.pose] = is_outlier[r.pose] || r.outlier;
      }
    }
    Axes& top = nf.figure.At(0, si);
    top.SetTitle(std::string(SensorTitle(s)) + ": per pose");
    top.SetYLog(true);
    top.SetXLabel("pose id");
    top.SetYLabel("|residual| " + unit);
    // Outlier rings first, so that the pose's own marker stays on top.
    std::vector<double> ox, oy;
    for (const auto& [pose, ss] : sum) {
      if (!is_outlier[pose]) continue;
      ox.push_back(pose);
      oy.push_back(std::sqrt(ss[0] / n[pose]));
    }
    if (!ox.empty()) {
      Style ring;
      ring.color = FailColor();
      ring.marker = MarkerShape::kCircle;
      ring.filled = false;
      ring.marker_size_pt = 11;
      top.Markers(ox, oy, ring, "flagged outlier");
    }
    for (const Series& ser : kSeries) {
      std::vector<double> x, y;
      for (const auto& [pose, ss] : sum) {
        if (is_train[pose] != ser.train) continue;
        x.push_back(pose);
        y.push_back(std::sqrt(ss[ser.after ? 0 : 1] / n[pose]));
      }
      if (!x.empty()) top.Markers(x, y, style(ser.after, ser.train), ser.label);
    }
    if (sum.empty()) top.SetNote("no pose residuals in " + pose_unit);

    Axes& bottom = nf.figure.At(1, si);
    bottom.SetTitle(std::string(SensorTitle(s)) + ": per plateau");
    bottom.SetYLog(true);
    bottom.SetXLabel("temperature [°C]");
    const std::string rms_unit = sq.rms_unit.empty() ? pose_unit : sq.rms_unit;
    bottom.SetYLabel("RMS residual [" + rms_unit + "]");
    for (const Series& ser : kSeries) {
      std::vector<std::pair<double, double>> pts;
      for (const PlateauQuantities& p : sq.plateaus) {
        if (!p.converged || p.rms_unit != rms_unit) continue;
        const double v = ser.after ? (ser.train ? p.rms_train : p.rms_test)
                                   : (ser.train ? p.rms_raw_train : p.rms_raw_test);
        pts.push_back({p.temp_c, v});
      }
      std::sort(pts.begin(), pts.end());
      std::vector<double> x, y;
      for (auto [t, v] : pts) {
        x.push_back(t);
        y.push_back(v);
      }
      Style st = style(ser.after, ser.train);
      st.line_width_pt = 1.0;
      if (!x.empty()) bottom.Line(x, y, st, ser.label);
    }
    if (sq.plateaus_converged == 0) bottom.SetNote("no converged plateau fit");
  }
  return nf;
}

// ---------------------------------------------------------------- (d)
NamedFigure CompensationFigure(const UnitQuantities& q, const Limits& limits, double width_pt) {
  NamedFigure nf;
  nf.file = "compensation.png";
  nf.caption =
      "Worst-case error over 26 input directions, against each plateau's own fit: "
      "calibration frozen at T_ref = " +
      Temp(q.t_ref_c) + " vs thermal compensation with the model.";
  nf.width_pt = width_pt;
  nf.height_pt = width_pt * 0.40;
  nf.figure = Figure(1, 2);
  nf.figure.SetTitle("Compensated vs uncompensated error over temperature");
  nf.figure.SetSharedLegend(true);
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const SensorQuantities& sq = q.sensor[si];
    Axes& ax = nf.figure.At(0, si);
    ax.SetTitle(s == Sensor::kAccel
                    ? std::string("Accelerometer at 1 g")
                    : "Gyroscope at " + FormatCompact(sq.reference_input, 3) + " °/s");
    ax.SetXLabel("temperature [°C]");
    ax.SetYLabel("worst-case error [" + sq.error_unit + "]");
    ax.SetYLog(true);
    std::vector<std::pair<double, std::array<double, 2>>> pts;
    for (const PlateauQuantities& p : sq.plateaus) {
      if (p.converged) pts.push_back({p.temp_c, {p.error_fixed, p.error_compensated}});
    }
    std::sort(pts.begin(), pts.end(),
              [](const auto& a, const auto& b) { return a.first < b.first; });
    std::vector<double> x, fixed, comp;
    for (const auto& [t, e] : pts) {
      x.push_back(t);
      fixed.push_back(e[0]);
      comp.push_back(e[1]);
    }
    Style sf = PaletteStyle(1);
    sf.marker = MarkerShape::kSquare;
    sf.dash = DashPattern::kDashed;
    Style sc = PaletteStyle(0);
    if (!x.empty()) {
      ax.Line(x, fixed, sf, "calibration frozen at " + Temp(q.t_ref_c));
      ax.Line(x, comp, sc, "thermal compensation");
    } else {
      ax.SetNote("no converged plateau fit");
    }
    const double lim = limits.sensor[si].compensated_error_max;
    if (std::isfinite(lim) && lim > 0) {
      Style ls;
      ls.color = FailColor();
      ls.marker = MarkerShape::kNone;
      ls.dash = DashPattern::kDashDot;
      ls.line_width_pt = 1.0;
      ax.HLine(lim, ls, "limit (compensated)");
    }
  }
  return nf;
}

// ---------------------------------------------------------------- (e)
bool AllanFigure(const UnitQuantities& q, NamedFigure* out, double width_pt) {
  bool any = false;
  for (const SensorQuantities& sq : q.sensor) any = any || !sq.noise.empty();
  if (!any) return false;
  NamedFigure nf;
  nf.file = "allan.png";
  nf.width_pt = width_pt;
  nf.height_pt = width_pt * 0.42;
  nf.figure = Figure(1, 2);
  nf.figure.SetTitle("Allan deviation");
  nf.figure.SetSharedLegend(true);
  std::string where;
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const SensorQuantities& sq = q.sensor[si];
    Axes& ax = nf.figure.At(0, si);
    ax.SetXLog(true);
    ax.SetYLog(true);
    ax.SetXLabel("averaging time τ [s]");
    ax.SetYLabel("Allan deviation [" + sq.instability_unit + "]");
    if (sq.noise.empty()) {
      ax.SetTitle(SensorTitle(s));
      ax.SetNote("no noise statistics");
      continue;
    }
    const NoiseQuantities* best = &sq.noise[0];
    for (const NoiseQuantities& n : sq.noise) {
      if (std::fabs(n.temp_c - q.t_ref_c) < std::fabs(best->temp_c - q.t_ref_c)) best = &n;
    }
    ax.SetTitle(std::string(SensorTitle(s)) + ", plateau " + std::to_string(best->plateau) + " (" +
                Temp(best->temp_c) + ")");
    if (where.empty())
      where = "plateau " + std::to_string(best->plateau) + " (" + Temp(best->temp_c) + ")";
    static const char* kAxisLabel[] = {"x axis", "y axis", "z axis"};
    for (int a = 0; a < 3; ++a) {
      Style st = PaletteStyle(a);
      st.marker_size_pt = 3.5;
      ax.Line(best->tau_s, best->adev[a], st, kAxisLabel[a]);
    }
  }
  nf.caption = "Overlapping Allan deviation of the static interval of " + where +
               ", the plateau nearest T_ref (" + std::string(SensorLower(Sensor::kAccel)) +
               " in µg, " + SensorLower(Sensor::kGyro) + " in °/h).";
  *out = std::move(nf);
  return true;
}

NamedFigure AgingFigure(const AgingHistory& history, double width_pt) {
  NamedFigure nf;
  nf.width_pt = width_pt;
  nf.height_pt = width_pt * 0.42;
  nf.file = "aging.png";
  nf.caption =
      "Aging: each sensitivity and bias at T_ref in the unit's calibrations (the calibration "
      "database), as its change since the first calibration over the 1σ of that change; "
      "beyond ±3σ the parameter has moved.";
  nf.figure = Figure(1, 2);
  nf.figure.SetTitle("Parameters across calibrations");
  nf.figure.SetSharedLegend(true);
  std::vector<double> x(history.dates.size());
  for (size_t c = 0; c < x.size(); ++c) x[c] = static_cast<double>(c);
  for (Sensor sensor : kSensors) {
    Axes& ax = nf.figure.At(0, static_cast<int>(sensor));
    ax.SetTitle(SensorTitle(sensor));
    if (sensor == Sensor::kAccel) ax.SetYLabel("change since first / 1σ");
    ax.SetXLabel("calibration");
    ax.SetXTicks(x, history.dates);
    ax.SetXLimits(-0.5, static_cast<double>(x.size()) - 0.5);
    int n = 0;
    for (int i = kKx; i <= kBz; ++i) {
      const std::string name = std::string(SensorName(sensor)) + "." + ParamNames()[i];
      const auto it = std::find_if(history.series.begin(), history.series.end(),
                                   [&](const AgingSeries& a) { return a.name == name; });
      if (it == history.series.end() || it->values.size() != x.size()) continue;
      std::vector<double> z(x.size(), NAN);
      for (size_t c = 0; c < x.size(); ++c) {
        const double sd = std::hypot(it->std_devs[c], it->std_devs[0]);
        if (sd > 0) z[c] = (it->values[c] - it->values[0]) / sd;
      }
      z[0] = 0;
      Style st = PaletteStyle(n++);
      ax.Line(x, z, st, ParamNames()[i]);
    }
    Style limit;
    limit.color = FailColor();
    limit.marker = MarkerShape::kNone;
    limit.dash = DashPattern::kDashDot;
    limit.line_width_pt = 1.0;
    ax.HLine(3, limit, "±3σ");
    ax.HLine(-3, limit);
  }
  return nf;
}

std::vector<NamedFigure> UnitFigures(const PlateausArtifact& plateaus, const FitArtifact& fit,
                                     const ThermalModel& model, const UnitQuantities& q,
                                     const QuantityOptions& qopt, const Limits& limits,
                                     double width_pt) {
  std::vector<NamedFigure> out;
  out.push_back(TemperatureProfileFigure(plateaus, &fit, width_pt));
  out.push_back(CompensationFigure(q, limits, width_pt));
  for (Sensor s : kSensors) {
    const Eigen::Vector3d& zero = qopt.zero_counts[static_cast<int>(s)];
    out.push_back(ParameterFigure(s, ParamGroup::kSensitivity, fit, model, zero, width_pt));
    out.push_back(ParameterFigure(s, ParamGroup::kBias, fit, model, zero, width_pt));
    out.push_back(ParameterFigure(s, ParamGroup::kMisalignment, fit, model, zero, width_pt));
  }
  out.push_back(ResidualFigure(fit, q, width_pt));
  NamedFigure allan;
  if (AllanFigure(q, &allan, width_pt)) out.push_back(std::move(allan));
  return out;
}

}  // namespace chambercal::report
