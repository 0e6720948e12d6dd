// `chambercal thermal fit.json -o model.json [--plateaus plateaus.json --joint]`:
// the temperature model (thermal/thermal_fit.h, thermal/joint_fit.h).
#include <memory>
#include <optional>

#include "app/commands.h"
#include "core/artifacts.h"
#include "core/error.h"
#include "thermal/joint_fit.h"
#include "thermal/offsets_model.h"
#include "thermal/thermal_fit.h"

namespace chambercal::app {
namespace {

struct ThermalArgs {
  std::string fit;
  std::string output;
  std::string criterion = "aic";
  std::string branch = "pooled";
  std::string first_plateau = "next";
  bool no_hysteresis = false;
  bool verbose = false;
  ThermalOptions options;
  // Joint refinement.
  std::string plateaus;
  bool joint = false;
  std::string joint_mode = "auto";
  std::string joint_poses = "training";
  std::string joint_selection = "eb";
  double gravity_mps2 = 0;
  bool accept_inconsistent = false;
  // Offsets-only fits: the base model the fit held k and alpha at.
  std::string base_model;
  bool strict = false;
};

// The offsets-only model of a `fit --mode offsets` fit.json
// (thermal/offsets_model.h); appends its notes to the report.
void CompleteOffsets(const ThermalArgs& a, const FitArtifact& fit, ThermalModel* model,
                     std::string* report) {
  if (a.joint) {
    throw Error(ErrorKind::kUsage, "--joint needs poses of known or varied orientation",
                "drop --joint for an offsets-only fit");
  }
  std::optional<ThermalModel> base;
  if (!a.base_model.empty()) base = ReadModel(a.base_model);
  std::vector<std::string> warnings;
  CompleteOffsetsModel(fit, base ? &*base : nullptr, model, &warnings);
  *report += base ? "\n  offsets only: k and alpha from the base model " + a.base_model
                  : std::string("\n  offsets only: k and alpha nominal, not calibrated");
  for (const std::string& w : warnings) *report += "\n  warning: " + w;
}

// --strict: a sensor not determined fails the stage (exit 5, no output);
// --joint needs both sensors.
void CheckDeterminedSensors(const ThermalArgs& a, const ThermalModel& model) {
  for (Sensor s : kSensors) {
    if (model.Determined(s)) continue;
    const std::string what =
        std::string(SensorName(s)) + " is " + model.not_determined_reason[static_cast<int>(s)];
    if (a.strict) {
      throw Error(ErrorKind::kNumerical, what,
                  "drop --strict to write the other sensor's model with this one marked "
                  "not_determined");
    }
    if (a.joint) {
      throw Error(ErrorKind::kUsage, "--joint refines both sensors, but the " + what,
                  "drop --joint to write the two-stage model of the other sensor");
    }
  }
}

// Refuses a fit.json with a plateau fit that failed the consistency gate
// (fit/consistency.h): its parameters come from a model the data contradict.
void CheckConsistentFits(const FitArtifact& fit, const std::string& path) {
  for (const PlateauFit& p : fit.plateaus) {
    for (Sensor s : kSensors) {
      const SensorFit& f = p.sensor[static_cast<int>(s)];
      if (f.status != kStatusInconsistent) continue;
      throw Error(ErrorKind::kInput,
                  "plateau " + std::to_string(p.plateau) + " " + SensorName(s) +
                      ": the fit is inconsistent with its noise, " + ConsistencyText(f) +
                      "; the data or the model is wrong (lever arm, g-sensitivity, clipping, a "
                      "mislabelled pose?)",
                  "fix the data or the model and re-run fit, or pass --accept-inconsistent to "
                  "use the fit anyway",
                  {path, 0, 0});
    }
  }
}

void Run(const ThermalArgs& a) {
  ThermalOptions options = a.options;
  options.criterion = a.criterion == "loo"    ? ThermalOptions::Criterion::kLeaveOneOut
                      : a.criterion == "aicc" ? ThermalOptions::Criterion::kAicc
                                              : ThermalOptions::Criterion::kAic;
  options.branch = a.branch == "heating"   ? ThermalOptions::Branch::kHeating
                   : a.branch == "cooling" ? ThermalOptions::Branch::kCooling
                                           : ThermalOptions::Branch::kPooled;
  options.first_joins_next_branch = a.first_plateau == "next";
  options.hysteresis = !a.no_hysteresis;
  if (a.joint && a.plateaus.empty()) {
    throw Error(ErrorKind::kUsage, "--joint needs the pose data",
                "pass --plateaus plateaus.json (the input of `chambercal fit`)");
  }
  const FitArtifact fit = ReadFit(a.fit);
  if (!a.accept_inconsistent) CheckConsistentFits(fit, a.fit);
  ThermalSummary summary;
  ThermalModel model = FitThermalModel(options, fit, &summary);
  CheckDeterminedSensors(a, model);
  std::string report = a.verbose ? summary.FullReport() : summary.BriefReport();
  if (IsOffsetsFit(fit)) {
    CompleteOffsets(a, fit, &model, &report);
  } else if (!a.base_model.empty()) {
    throw Error(ErrorKind::kUsage, "--base-model is for a `fit --mode offsets` fit.json",
                "drop --base-model");
  }
  if (a.joint) {
    const PlateausArtifact plateaus = ReadPlateaus(a.plateaus);
    if (!plateaus.plan.rotations.empty()) {
      // The joint problem evaluates plan poses; a turn is not one.
      throw Error(ErrorKind::kUsage,
                  "--joint does not use the plan's known-angle rotations, which determine the "
                  "gyroscope of " +
                      a.plateaus,
                  "drop --joint to write the two-stage model");
    }
    JointOptions jo;
    const bool reference_free = a.joint_mode == "reference_free" ||
                                (a.joint_mode == "auto" && fit.mode == "reference_free");
    jo.mode =
        reference_free ? JointOptions::Mode::kReferenceFree : JointOptions::Mode::kKnownOrientation;
    jo.poses = a.joint_poses == "all" ? JointOptions::PoseSelection::kAll
                                      : JointOptions::PoseSelection::kTraining;
    jo.selection = a.joint_selection == "grow" ? JointOptions::Selection::kScoreGrowth
                   : a.joint_selection == "eb"   ? JointOptions::Selection::kEmpiricalBayes
                                                 : JointOptions::Selection::kJointAic;
    jo.average_models = a.joint_selection == "average";
    jo.plateaus = summary.model_plateaus;
    jo.gravity_mps2 = a.gravity_mps2 > 0 ? a.gravity_mps2 : fit.gravity_mps2;
    JointSummary js;
    model = RefineThermalModel(jo, plateaus, &fit, model, &js);
    report += "\n" + js.BriefReport();
  }
  WriteModel(model, a.output);
  PrintSummary(report + "\n  -> " + a.output);
}

}  // namespace

void AddThermalCommand(CLI::App& app) {
  auto args = std::make_shared<ThermalArgs>();
  CLI::App* cmd = app.add_subcommand(
      "thermal",
      "Temperature model (model.json): every parameter a polynomial in (T - t_ref)\n"
      "  two-stage (default): the per-plateau fits of fit.json regressed on temperature by\n"
      "    weighted least squares, order per parameter by --criterion, coefficient covariance,\n"
      "    hysteresis report when the sweep heats and cools;\n"
      "  --joint: then refined by one least-squares problem over the poses of all plateaus\n"
      "    (parameters evaluated at each pose's temperature), e.g.\n"
      "    chambercal thermal fit.json --plateaus plateaus.json --joint -o model.json\n"
      "  A sensor whose fits are not_determined at every plateau is written as\n"
      "  {\"status\": \"not_determined\", \"reason\": ...} and the other sensor is modelled\n"
      "  (exit 0; exit 5 when no sensor is determined, or with --strict).");
  cmd->add_option("fit", args->fit, "fit.json written by `chambercal fit`")->required();
  cmd->add_option("-o,--output", args->output, "model.json to write")->required();
  cmd->add_option("--t-ref-c", args->options.t_ref_c,
                  "reference temperature of the polynomials [degC]")
      ->capture_default_str();
  cmd->add_option("--max-order", args->options.max_order, "highest polynomial order tried")
      ->check(CLI::Range(0, 6))
      ->capture_default_str();
  cmd->add_option("--order", args->options.fixed_order,
                  "use this order for every parameter instead of selecting (-1: select)")
      ->check(CLI::Range(-1, 6))
      ->capture_default_str();
  cmd->add_option("--criterion", args->criterion,
                  "order selection: aic (Akaike, known variances: chi2 + 2k), aicc (small-sample "
                  "corrected) or loo (leave-one-plateau-out error)")
      ->check(CLI::IsMember({"aic", "aicc", "loo"}))
      ->capture_default_str();
  cmd->add_option("--branch", args->branch,
                  "plateaus the written model uses: pooled (both branches), heating or cooling")
      ->check(CLI::IsMember({"pooled", "heating", "cooling"}))
      ->capture_default_str();
  cmd->add_option("--first-plateau", args->first_plateau,
                  "branch of the plateau labelled 'first': next (the branch of the plateau after "
                  "it) or none")
      ->check(CLI::IsMember({"next", "none"}))
      ->capture_default_str();
  cmd->add_flag("--no-hysteresis", args->no_hysteresis,
                "do not fit the heating and cooling branches separately");
  cmd->add_option("--hysteresis-z", args->options.hysteresis_z_threshold,
                  "|z| above which a heating-cooling difference is reported significant")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--min-span-c", args->options.min_span_c,
                  "smallest temperature span [degC] of the plateaus that makes a temperature model")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_flag("--constant", args->options.allow_constant,
                "with a single plateau or a span below --min-span-c, write a constant model "
                "(method \"constant\") instead of failing");
  cmd->add_option("--plateaus", args->plateaus,
                  "plateaus.json (pose data) for the joint refinement");
  cmd->add_flag("--joint", args->joint,
                "refine the two-stage model jointly over all poses (needs --plateaus; not for "
                "plans with known-angle rotation rows)");
  cmd->add_option("--joint-mode", args->joint_mode,
                  "auto (fit.json's mode), known_orientation, or reference_free (per-pose "
                  "gravity directions as unknowns, gauge alpha_xy = alpha_xz = alpha_yx = 0)")
      ->check(CLI::IsMember({"auto", "known_orientation", "reference_free"}))
      ->capture_default_str();
  cmd->add_option("--joint-poses", args->joint_poses,
                  "poses the joint refinement uses: training (those the fit trained on) or all")
      ->check(CLI::IsMember({"training", "all"}))
      ->capture_default_str();
  cmd->add_option("--joint-selection", args->joint_selection,
                  "polynomial orders of the joint refinement: eb (empirical-Bayes shrinkage of "
                  "the largest model's coefficients), aic (stepwise joint AIC on the pose "
                  "residuals), average (Akaike-weighted average of the models near the AIC "
                  "choice) or grow (raise an order while its score test passes); model.json "
                  "records the rule that ran (joint.<sensor>.selection)")
      ->check(CLI::IsMember({"eb", "aic", "average", "grow"}))
      ->capture_default_str();
  cmd->add_option("--gravity", args->gravity_mps2,
                  "local gravity [m/s^2] for the joint refinement (default: fit.json's)");
  cmd->add_flag("--accept-inconsistent", args->accept_inconsistent,
                "use plateau fits that failed fit's consistency gate (status \"inconsistent\": "
                "chi-square far above the noise) instead of refusing them");
  cmd->add_option("--base-model", args->base_model,
                  "offsets-only fit (fit --mode offsets with --base-model): the same model.json, "
                  "whose scale and misalignment polynomials the model carries");
  cmd->add_flag("--strict", args->strict,
                "fail (exit 5, no output) when a sensor is not determined at any plateau; by "
                "default the other sensor is modelled and this one marked not_determined");
  cmd->add_flag("-v,--verbose", args->verbose,
                "print the order and leave-one-plateau-out error of every parameter");
  cmd->callback([args] { Run(*args); });
}

}  // namespace chambercal::app
