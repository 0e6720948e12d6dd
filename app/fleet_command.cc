// `chambercal fleet`: batch summary of many units' thermal models (and fits).
#include <map>
#include <memory>

#include "app/commands.h"
#include "core/artifacts.h"
#include "core/error.h"
#include "report/fleet.h"

namespace chambercal::app {

void AddFleetOutlierOptions(CLI::App* cmd, report::FleetOptions* options) {
  cmd->add_option("--outlier-alpha", options->outlier_alpha,
                  "probability that a fleet of clean units gets any outlier flag; sets the "
                  "robust z threshold z*(n) of each metric (see report/fleet.h)")
      ->capture_default_str()
      ->check(CLI::Range(1e-9, 0.5));
  cmd->add_option("--outlier-z", options->outlier_z,
                  "fixed robust z threshold instead of z*(n) (0: z*(n) from --outlier-alpha)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--outlier-min-units", options->outlier_min_units,
                  "fewest units with a metric for its robust z to flag outliers (fewer: judged "
                  "against the limits only; see report/fleet.h)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
}

void AddFleetCommand(CLI::App& app) {
  struct Args {
    std::vector<std::string> models, fits;
    std::string out;
    report::FleetOptions options;
    bool no_pdf = false, no_csv = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "fleet", "summarise a batch of units: parameter distributions, yield, outliers, links");
  cmd->add_option("models", args->models, "model.json of each unit (from `chambercal thermal`)")
      ->required();
  cmd->add_option("--fit", args->fits,
                  "fit.json files (from `chambercal fit`), matched to the models by unit id");
  cmd->add_option("-o,--output", args->out, "output folder (replaced atomically)")->required();
  cmd->add_option("--limits", args->options.limits_path,
                  "limits JSON (format chambercal/limits/1, see report/limits.h)");
  cmd->add_option("--profile", args->options.sensor_profile,
                  "sensor profile of the units (nominal zero output, default limits)");
  cmd->add_option("--profiles-dir", args->options.profiles_dir, "folder of sensor profiles");
  cmd->add_option("--sensor-class", args->options.sensor_class,
                  "class of the default limits without --limits/--profile")
      ->capture_default_str()
      ->check(CLI::IsMember({"consumer", "industrial", "tactical"}));
  cmd->add_option("--report-pattern", args->options.report_pattern,
                  "folder of each unit's report; {unit} = unit id, {model_dir} = folder of its "
                  "model.json")
      ->capture_default_str();
  AddFleetOutlierOptions(cmd, &args->options);
  cmd->add_option("--dpi", args->options.dpi, "PNG resolution [pixels per inch]")
      ->capture_default_str()
      ->check(CLI::Range(30.0, 600.0));
  cmd->add_flag("--no-pdf", args->no_pdf, "do not write fleet.pdf");
  cmd->add_flag("--no-csv", args->no_csv, "do not write fleet.csv");
  cmd->callback([args] {
    report::FleetOptions options = args->options;
    options.write_pdf = !args->no_pdf;
    options.write_csv = !args->no_csv;
    std::vector<report::FleetUnit> units;
    std::map<std::string, size_t> index;
    for (const std::string& path : args->models) {
      report::FleetUnit u;
      u.model_path = path;
      u.model = ReadModel(path);
      RequireDeterminedSensors(u.model, path, "the fleet summary");
      index[u.model.unit_id] = units.size();
      units.push_back(std::move(u));
    }
    for (const std::string& path : args->fits) {
      FitArtifact fit = ReadFit(path);
      const auto it = index.find(fit.unit_id);
      if (it == index.end()) {
        ThrowInput({path, 0, 0}, "fit of unit '" + fit.unit_id + "' has no model among the inputs",
                   "pass the unit's model.json too, or drop this fit");
      }
      report::FleetUnit& u = units[it->second];
      if (u.fit) {
        ThrowInput({path, 0, 0},
                   "second fit for unit '" + fit.unit_id + "' (first: " + u.fit_path + ")",
                   "pass one fit per unit");
      }
      u.fit_path = path;
      u.fit = std::move(fit);
    }
    const report::FleetSummary summary = report::WriteFleetReport(options, units, args->out);
    PrintSummary(summary.BriefReport());
  });
}

}  // namespace chambercal::app
