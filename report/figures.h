// The report's figures, built from the artifacts (data only; drawing is done
// by report/plot.h onto PNG or PDF surfaces).
#pragma once

#include <string>
#include <vector>

#include "core/artifacts.h"
#include "report/limits.h"
#include "report/plot.h"
#include "report/quantities.h"
#include "report/report.h"

namespace chambercal::report {

// A figure with its file name (PNG, in the report folder), caption and size.
struct NamedFigure {
  std::string file;     // e.g. "accel_bias.png"
  std::string caption;  // one sentence, shown under the figure
  double width_pt = 0, height_pt = 0;
  Figure figure{1, 1};
};

enum class ParamGroup { kSensitivity, kBias, kMisalignment };

// (a) Temperature over time with the plateaus shaded (red when a plateau's
// fit did not converge) and the settled pose runs marked.
NamedFigure TemperatureProfileFigure(const PlateausArtifact& plateaus, const FitArtifact* fit,
                                     double width_pt);
// (b) One parameter group of one sensor against temperature: per-plateau fit
// values with ±1σ error bars (by sweep direction; non-converged fits as red
// crosses on the nearest edge when out of range), the thermal model and its
// ±1σ band. Sensitivity is drawn as the deviation from k(T_ref) in ppm, bias
// in mg or °/s (after subtracting the nominal `zero_counts`), misalignment
// in mrad.
NamedFigure ParameterFigure(Sensor sensor, ParamGroup group, const FitArtifact& fit,
                            const ThermalModel& model, const Eigen::Vector3d& zero_counts,
                            double width_pt);
// (c) Residuals: per pose (RMS over converged plateaus of |residual|) and per
// plateau (RMS, from q), train vs test, before vs after calibration. Pose
// residuals are shown in the fit's residual unit when it states one.
NamedFigure ResidualFigure(const FitArtifact& fit, const UnitQuantities& q, double width_pt);
// (d) Worst-case error with the thermal model vs a calibration frozen at T_ref.
NamedFigure CompensationFigure(const UnitQuantities& q, const Limits& limits, double width_pt);
// (e) Allan deviation of both sensors at the plateau nearest T_ref. Returns
// false (and leaves *out alone) when no plateau has noise statistics.
bool AllanFigure(const UnitQuantities& q, NamedFigure* out, double width_pt);

// All figures of a unit report, in report order.
// (f) Aging: per sensor, each sensitivity and bias at T_ref across the
// unit's calibrations, as the change since the first calibration over the
// 1 sigma of that change (z), with the +-3 sigma lines.
NamedFigure AgingFigure(const AgingHistory& history, double width_pt);

std::vector<NamedFigure> UnitFigures(const PlateausArtifact& plateaus, const FitArtifact& fit,
                                     const ThermalModel& model, const UnitQuantities& q,
                                     const QuantityOptions& qopt, const Limits& limits,
                                     double width_pt);

}  // namespace chambercal::report
