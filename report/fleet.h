// Fleet summary: the distribution of every calibrated parameter and thermal
// coefficient across a batch of units, yield against limits, outliers, and a
// table linking each unit to its own report.
//
//   out_dir/index.html   strip plots, statistics, per-unit table with links
//   out_dir/*.png        one strip-plot figure per sensor and parameter group
//   out_dir/fleet.pdf    the same content as a PDF (optional)
//   out_dir/fleet.csv    one row per unit: verdict and every metric
//
// Outliers: robust z-score z = 0.6745 (x - median) / MAD (Iglewicz and
// Hoaglin), for metrics with at least outlier_min_units units (fewer: no z,
// the units are judged against the limits only). A unit is flagged when |z|
// exceeds z*(n) = RobustZThreshold(n, outlier_alpha / m) (report/
// outlier_threshold.h), m the number of metrics scored on the page: a fleet
// of n clean units (normally distributed metrics) then gets any flag with
// probability <= outlier_alpha. When MAD is zero (more than half the units
// identical) the mean absolute deviation from the median scaled by 1.2533
// replaces 0.6745 / MAD's denominator; when that is zero too, no unit is
// flagged.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "core/artifacts.h"

namespace chambercal::report {

struct FleetUnit {
  std::string model_path;  // shown, and the base of {model_dir} in report links
  ThermalModel model;
  std::string fit_path;  // empty when there is no fit for the unit
  std::optional<FitArtifact> fit;
};

struct FleetOptions {
  // Width of every plot [in] and PNG resolution [pixels per inch].
  double plot_width_in = 8.0;
  double dpi = 120;
  // Limits file (schema in report/limits.h). Empty: the defaults of
  // `sensor_class`, refined by `sensor_profile` when given.
  std::string limits_path;
  // Sensor class for default limits ("consumer", "industrial", "tactical");
  // used when sensor_profile is empty or not recognised.
  std::string sensor_class = "consumer";
  // Sensor profile of the units (name or path, see core/profile.h). Gives the
  // nominal zero output subtracted from biases and the default limits. Empty:
  // none (biases shown raw, class defaults).
  std::string sensor_profile;
  // Folder of sensor profiles; empty: DefaultProfilesDir().
  std::string profiles_dir;
  // Probability that a fleet of clean units gets any outlier flag on the
  // page: the threshold z*(n) of a metric of n units is the level its largest
  // |robust z| exceeds with probability outlier_alpha / m for n iid normal
  // values (m metrics scored), see report/outlier_threshold.h. In (0, 0.5].
  double outlier_alpha = 0.01;
  // Fixed |robust z| threshold instead of z*(n) (e.g. 3.5, the
  // Iglewicz-Hoaglin recommendation, which flags some clean unit on most
  // pages of a few dozen metrics); 0: z*(n).
  double outlier_z = 0;
  // Fewest units with a value of a metric for its robust z to flag outliers.
  // Why a floor: of n values the median's own deviation is 0 (odd n) or
  // shared by the two middle values (even n), so the MAD is small as soon as
  // ⌊n/2⌋ values lie near the median: P(MAD < εσ) ∝ ε^⌊n/2⌋, and the z of a
  // clean unit has a power tail P(|z| > t) ∝ t^-⌊n/2⌋ (the tail of Student's
  // t with ν = ⌊n/2⌋ degrees of freedom). z*(n) accounts for that tail, but
  // it is then so high that only gross outliers are flagged: at α = 0.01 and
  // the 52 metrics of a page with fits, z*(n) = 10⁴ for 3 units, 48 for 6,
  // 27 for 8, 14 for 12, 7.5 for 30, 5.7 for 100 (a unit 10σ off has z ≈ 10).
  // Below 8 units (ν < 4) a flag is out of reach for all but absurd values,
  // and the page says the units are judged against the limits only.
  int outlier_min_units = 8;
  // Folder of each unit's report, from which the links to its index.html and
  // datasheet.pdf are made. "{unit}" is replaced by the unit id and
  // "{model_dir}" by the folder of its model.json (as given, "." when none).
  // Links are written relative to out_dir.
  std::string report_pattern = "{model_dir}/report";
  // Gyroscope rate [°/s] for compensation errors (0: 100 °/s, the models carry
  // no pose plan).
  double reference_rate_dps = 0;
  bool write_pdf = true;
  bool write_csv = true;
};

// Distribution of one metric over the units that have it.
struct FleetMetric {
  std::string sensor;          // "accel" / "gyro"
  std::string group;           // "sensitivity", "bias", "misalignment", "residuals"
  std::string name;            // e.g. "b_x", "d(b_x)/dT"
  std::string unit;            // display unit
  std::vector<double> values;  // per unit (input order); NaN where missing
  int n = 0;
  double mean = 0, std = 0, min = 0, max = 0, median = 0, mad = 0;
  // n >= FleetOptions::outlier_min_units: z and outliers are evaluated.
  bool outliers_evaluated = false;
  double z_threshold = NAN;   // z*(n) or FleetOptions::outlier_z, when evaluated
  std::vector<double> z;      // robust z per unit (NaN where missing or not evaluated)
  std::vector<int> outliers;  // unit indices with |z| > z_threshold
};

// Statistics of `m.values` and, with options.outlier_min_units values or
// more, their robust z-scores against z*(n) for `metrics_scored` metrics on
// the page (or options.outlier_z when > 0); fills every other field.
void ComputeFleetStatistics(const FleetOptions& options, int metrics_scored, FleetMetric* m);

struct FleetSummary {
  int units = 0;
  int passed = 0, failed = 0;
  int units_with_fit = 0;
  std::vector<std::string> outliers;  // "IMU-7: accel b_x (z = 5.1)"
  // Copied from FleetOptions; units < outlier_min_units: no outlier flags.
  int outlier_min_units = 0;
  std::vector<std::string> files;  // written into out_dir, sorted
  std::vector<std::string> warnings;
  double seconds = 0;

  std::string BriefReport() const;
};

// Throws chambercal::Error: kInput for duplicate units, a fit without a
// model, mismatched output units or a bad limits file; kIo for output
// problems (a previous fleet report is then untouched); kUsage for no units.
FleetSummary WriteFleetReport(const FleetOptions& options, const std::vector<FleetUnit>& units,
                              const std::string& out_dir);

}  // namespace chambercal::report
