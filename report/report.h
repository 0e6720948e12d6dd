// The report stage: one unit's HTML report, PNG plots and PDF datasheet from
// its plateaus, per-plateau fits and thermal model.
//
//   out_dir/index.html      self-contained page (inline CSS, no scripts, no
//                           network); the PNGs beside it or embedded
//   out_dir/*.png           the plots (see report/figures.h)
//   out_dir/datasheet.pdf   the same content on A4 pages, vector plots
//   out_dir/.chambercal-report  marker (see report/staging_dir.h)
//
// The folder is built beside out_dir and swapped into place at the end, so a
// failed or killed run never leaves a half report.
#pragma once

#include <string>
#include <vector>

#include "core/artifacts.h"

namespace chambercal::report {

// Earlier calibrations of the unit (the calibration database, `db`), for the
// datasheet's aging figure: one date per calibration, oldest first, and per
// parameter at T_ref ("accel.k_x", ...) its value and 1 sigma in each
// (NaN where a calibration lacks it).
struct AgingSeries {
  std::string name;
  std::vector<double> values, std_devs;
};
struct AgingHistory {
  std::vector<std::string> dates;
  std::vector<AgingSeries> series;
};

struct ReportOptions {
  // Width of every plot [in]; each figure's height follows from its layout.
  double plot_width_in = 8.0;
  // Resolution of the PNGs [pixels per inch]: 8 in at 120 dpi is 960 px wide.
  double dpi = 120;
  // Limits file (JSON, schema in report/limits.h). Empty: defaults for the
  // unit's sensor class, refined by its sensor profile when one is found.
  std::string limits_path;
  // Folder of sensor profiles (datasets/profiles) in which the unit's
  // plateaus.sensor_profile is looked up, for the nominal zero output
  // subtracted from biases and for default limits. Empty: DefaultProfilesDir()
  // (core/profile.h). A profile that is not found is a warning, not an error.
  std::string profiles_dir;
  // Look the sensor profile up at all.
  bool use_profile = true;
  // Write datasheet.pdf.
  bool write_pdf = true;
  // Embed the PNGs in index.html as base64 data URIs (a single file that can
  // be mailed) instead of referencing the PNG files beside it. The PNG files
  // are written in both cases.
  bool embed_images = false;
  // Gyroscope input magnitude [°/s] at which compensation errors are
  // evaluated; 0: the largest rate of the pose plan (100 °/s if none).
  double reference_rate_dps = 0;
  // Threads that rasterise and PNG-encode the plots while the calling thread
  // draws the PDF.
  // 0: std::thread::hardware_concurrency(), at most 4; 1: everything on the
  // calling thread. The output files do not depend on it.
  int threads = 0;
  // Input file names, shown in the report (the command line sets them).
  std::string plateaus_path, fit_path, model_path;
  // The unit's calibration history; drawn (aging figure) when it holds at
  // least two calibrations.
  AgingHistory aging;
};

struct ReportSummary {
  std::string unit_id;
  std::string out_dir;
  bool pass = false;
  int checks_passed = 0, checks_failed = 0, checks_not_evaluated = 0;
  std::vector<std::string> failed_checks;  // "accel: bias at 25 °C = 96 mg (≤ 80 mg)"
  int plateaus = 0, plateaus_not_converged = 0;
  std::string limits_source;
  std::vector<std::string> files;  // written into out_dir, sorted
  int pdf_pages = 0;
  std::vector<std::string> warnings;
  double seconds = 0;  // wall time of WriteReport

  // One line: unit, verdict, checks, plateaus, output.
  std::string BriefReport() const;
};

// Writes the report of one unit into out_dir (replacing a previous report
// there). The three artifacts must belong to the same unit. Throws
// chambercal::Error: kInput for inconsistent artifacts or a bad limits file,
// kIo for output problems (the previous report, if any, is then untouched).
ReportSummary WriteReport(const ReportOptions& options, const PlateausArtifact& plateaus,
                          const FitArtifact& fit, const ThermalModel& model,
                          const std::string& out_dir);

}  // namespace chambercal::report
