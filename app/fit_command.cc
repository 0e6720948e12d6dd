#include <memory>

#include "app/commands.h"
#include "core/artifacts.h"
#include "core/error.h"
#include "core/gravity.h"
#include "fit/fit_stage.h"

namespace chambercal::app {
namespace {

struct FitArgs {
  std::string plateaus;
  std::string output;
  std::string split = "even-odd";
  std::vector<int> test_poses;
  std::string weighting = "pooled";
  double gravity = 0;
  double latitude_deg = 1000;
  double height_m = 0;
  bool strict = false;
  FitStageOptions options;
};

void Run(const FitArgs& a) {
  FitStageOptions options = a.options;
  if (a.split == "even-odd") {
    options.split = FitStageOptions::Split::kEvenOdd;
  } else if (a.split == "all") {
    options.split = FitStageOptions::Split::kAll;
  } else if (a.split == "explicit") {
    options.split = FitStageOptions::Split::kExplicit;
    options.test_poses = a.test_poses;
  } else {
    throw Error(ErrorKind::kUsage, "--split must be even-odd, all or explicit");
  }
  if (!a.test_poses.empty() && a.split != "explicit") {
    throw Error(ErrorKind::kUsage, "--test-poses needs --split explicit");
  }
  options.estimator.weighting = a.weighting == "per-pose" ? StaticFitOptions::Weighting::kPerPose
                                                          : StaticFitOptions::Weighting::kPooled;
  if (a.gravity > 0) options.gravity_mps2 = a.gravity;
  if (a.latitude_deg < 1000) options.gravity_mps2 = NormalGravity(a.latitude_deg, a.height_m);

  const PlateausArtifact plateaus = ReadPlateaus(a.plateaus);
  FitStageSummary summary;
  const FitArtifact fit = FitPlateaus(options, plateaus, &summary);
  if (a.strict && summary.not_converged > 0) {
    throw Error(ErrorKind::kNumerical,
                std::to_string(summary.not_converged) + " plateau fits did not converge",
                "inspect the plateaus or drop --strict to record them as not converged");
  }
  WriteFit(fit, a.output);
  PrintSummary(summary.BriefReport() + " -> " + a.output);
}

}  // namespace

void AddFitCommand(CLI::App& app) {
  auto args = std::make_shared<FitArgs>();
  CLI::App* cmd = app.add_subcommand(
      "fit", "Fit the 12 parameters of each sensor per temperature plateau (Ipopt, paper eq. 6)");
  cmd->add_option("plateaus", args->plateaus, "plateaus.json written by `chambercal ingest`")
      ->required();
  cmd->add_option("-o,--output", args->output, "fit.json to write")->required();
  cmd->add_option("--split", args->split,
                  "train/test split of the pose ids: even-odd (train even ids, test odd ids: 14/13 "
                  "of the 27-pose plan), all (train on all), explicit (see --test-poses)")
      ->capture_default_str();
  cmd->add_option("--test-poses", args->test_poses, "pose ids held out for testing (--split explicit)");
  cmd->add_option("--weighting", args->weighting,
                  "noise covariance of the pose means: pooled (over the plateau) or per-pose")
      ->check(CLI::IsMember({"pooled", "per-pose"}))
      ->capture_default_str();
  cmd->add_option("--gravity", args->gravity,
                  "local gravity [m/s^2]; default: the value ingest recorded");
  cmd->add_option("--latitude-deg", args->latitude_deg,
                  "site latitude for WGS84 normal gravity (with --height-m)");
  cmd->add_option("--height-m", args->height_m, "site ellipsoidal height [m]")->capture_default_str();
  cmd->add_option("--max-alpha-rad", args->options.estimator.max_alpha_rad,
                  "bound on every misalignment angle [rad]")
      ->capture_default_str();
  cmd->add_option("--sensitivity-bound", args->options.estimator.sensitivity_bound_fraction,
                  "bound on each sensitivity as a fraction of the profile's nominal value")
      ->capture_default_str();
  cmd->add_option("--max-iterations", args->options.estimator.solver.max_iterations,
                  "Ipopt iteration limit")
      ->capture_default_str();
  cmd->add_flag("--check-derivatives", args->options.estimator.solver.check_derivatives,
                "compare the analytic Jacobian with finite differences before each solve");
  cmd->add_flag("--strict", args->strict,
                "fail (exit 5, no output) when any plateau fit does not converge; by default such "
                "fits are written with converged=false and their status");
  cmd->callback([args] { Run(*args); });
}

}  // namespace chambercal::app
