#include <memory>

#include "app/commands.h"
#include "core/artifacts.h"
#include "core/error.h"
#include "thermal/thermal_fit.h"

namespace chambercal::app {
namespace {

struct ThermalArgs {
  std::string fit;
  std::string output;
  std::string criterion = "aicc";
  ThermalOptions options;
};

void Run(const ThermalArgs& a) {
  ThermalOptions options = a.options;
  options.criterion = a.criterion == "loo" ? ThermalOptions::Criterion::kLeaveOneOut
                                           : ThermalOptions::Criterion::kAicc;
  const FitArtifact fit = ReadFit(a.fit);
  ThermalSummary summary;
  const ThermalModel model = FitThermalModel(options, fit, &summary);
  WriteModel(model, a.output);
  PrintSummary(summary.BriefReport() + " -> " + a.output);
}

}  // namespace

void AddThermalCommand(CLI::App& app) {
  auto args = std::make_shared<ThermalArgs>();
  CLI::App* cmd = app.add_subcommand(
      "thermal", "Regress every parameter on temperature into one model (model.json)");
  cmd->add_option("fit", args->fit, "fit.json written by `chambercal fit`")->required();
  cmd->add_option("-o,--output", args->output, "model.json to write")->required();
  cmd->add_option("--t-ref-c", args->options.t_ref_c, "reference temperature of the polynomials [degC]")
      ->capture_default_str();
  cmd->add_option("--max-order", args->options.max_order, "highest polynomial order tried")
      ->check(CLI::Range(0, 6))
      ->capture_default_str();
  cmd->add_option("--criterion", args->criterion,
                  "order selection: aicc (corrected Akaike) or loo (leave-one-plateau-out error)")
      ->check(CLI::IsMember({"aicc", "loo"}))
      ->capture_default_str();
  cmd->callback([args] { Run(*args); });
}

}  // namespace chambercal::app
