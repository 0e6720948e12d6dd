// `chambercal report`: per-unit HTML report, PNG plots and PDF datasheet.
#include <filesystem>
#include <memory>

#include "app/commands.h"
#include "core/artifacts.h"
#include "core/error.h"
#include "db/calibration_db.h"
#include "report/report.h"

namespace chambercal::app {
namespace {

// The unit's calibrations in the database at `path` (oldest first) as the
// report's aging history.
report::AgingHistory AgingOf(const std::string& path, const std::string& unit_id) {
  if (!std::filesystem::exists(path)) {
    throw Error(ErrorKind::kIo, "calibration database " + path + " does not exist",
                "create it with `chambercal db add --db " + path + " ...`");
  }
  db::CalibrationDb database(path);
  const std::vector<db::CalibrationRecord> records = database.List(unit_id, true);
  report::AgingHistory out;
  for (const db::CalibrationRecord& r : records) out.dates.push_back(r.date.substr(0, 10));
  for (const db::FigureHistory& h : db::History(records)) {
    out.series.push_back({h.name, h.values, h.std_devs});
  }
  return out;
}

}  // namespace

void AddReportCommand(CLI::App& app) {
  struct Args {
    std::string plateaus, fit, model, out, db;
    report::ReportOptions options;
    bool no_pdf = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "report", "write a unit's HTML report, PNG plots and PDF datasheet (with PASS/FAIL)");
  cmd->add_option("--plateaus", args->plateaus, "plateaus.json (from `chambercal ingest`)")
      ->required();
  cmd->add_option("--fit", args->fit, "fit.json (from `chambercal fit`)")->required();
  cmd->add_option("--model", args->model, "model.json (from `chambercal thermal`)")->required();
  cmd->add_option("-o,--output", args->out,
                  "output folder (replaced atomically; created if missing)")
      ->required();
  cmd->add_option("--limits", args->options.limits_path,
                  "limits JSON (format chambercal/limits/1, see report/limits.h); default: "
                  "limits of the unit's sensor class and profile");
  cmd->add_option("--profiles-dir", args->options.profiles_dir,
                  "folder of sensor profiles (default: the built-in profiles folder)");
  cmd->add_option("--dpi", args->options.dpi, "PNG resolution [pixels per inch]")
      ->capture_default_str()
      ->check(CLI::Range(30.0, 600.0));
  cmd->add_option("--plot-width", args->options.plot_width_in, "plot width [in]")
      ->capture_default_str()
      ->check(CLI::Range(3.0, 30.0));
  cmd->add_option("--reference-rate", args->options.reference_rate_dps,
                  "gyroscope rate [deg/s] for compensation errors (0: largest rate of the plan)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--threads", args->options.threads,
                  "threads drawing the plots and the PDF (0: one per core, at most 4); the "
                  "output does not depend on it")
      ->capture_default_str()
      ->check(CLI::Range(0, 64));
  cmd->add_flag("--embed-images", args->options.embed_images,
                "embed the PNGs in index.html (one self-contained file)");
  cmd->add_flag("--no-pdf", args->no_pdf, "do not write datasheet.pdf");
  cmd->add_option("--db", args->db,
                  "calibration database (`chambercal db`): when it holds two or more "
                  "calibrations of the unit, the datasheet draws how its parameters moved "
                  "(aging)");
  cmd->callback([args] {
    report::ReportOptions options = args->options;
    options.write_pdf = !args->no_pdf;
    options.plateaus_path = args->plateaus;
    options.fit_path = args->fit;
    options.model_path = args->model;
    const PlateausArtifact plateaus = ReadPlateaus(args->plateaus);
    const FitArtifact fit = ReadFit(args->fit);
    const ThermalModel model = ReadModel(args->model);
    RequireDeterminedSensors(model, args->model, "the datasheet");
    if (!args->db.empty()) options.aging = AgingOf(args->db, plateaus.unit_id);
    const report::ReportSummary summary =
        report::WriteReport(options, plateaus, fit, model, args->out);
    PrintSummary(summary.BriefReport());
  });
}

}  // namespace chambercal::app
