#include <algorithm>
#include <map>
#include <memory>
#include <optional>

#include "app/commands.h"
#include "core/artifacts.h"
#include "core/error.h"
#include "core/gravity.h"
#include "core/profile.h"
#include "fit/fit_stage.h"
#include "fit/offsets_fit.h"
#include "fit/robust_loss.h"
#include "ingest/ingest.h"

namespace chambercal::app {
namespace {

struct FitArgs {
  std::string plateaus;
  std::string output;
  std::string mode = "known";
  std::string split = "all";
  std::vector<int> test_poses;
  std::string weighting = "pooled";
  std::string robust = "none";
  std::string lever_arm = "auto";
  bool no_g_sensitivity = false;
  std::string profile;
  std::string profiles_dir;
  bool no_profile = false;
  std::string crb_noise = "profile";
  double bias_bound_factor = 5;
  double gravity = 0;
  double latitude_deg = 1000;
  double height_m = 0;
  bool strict = false;
  std::string base_model;  // --mode offsets
  FitStageOptions options;
};

// --mode offsets (fit/offsets_fit.h): the reference is the base model, else
// the profile's nominal parameters.
void RunOffsets(const FitArgs& a, const PlateausArtifact& plateaus, const FitStageOptions& options,
                const std::string& profile_note) {
  OffsetsFitOptions o;
  o.nominal = options.nominal;
  // Without a profile a log in SI-like units has the unit's nominal scale.
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const double g = options.gravity_mps2 > 0 ? options.gravity_mps2 : plateaus.gravity_mps2;
    const double k = ingest::SiToUnit(plateaus.units[si], s == Sensor::kAccel, g);
    if (!o.nominal[si] && k > 0) {
      SensorParams p;
      p.k = Eigen::Vector3d::Constant(k);
      o.nominal[si] = p;
    }
  }
  o.gravity_mps2 = options.gravity_mps2;
  std::optional<ThermalModel> base;
  if (!a.base_model.empty()) base = ReadModel(a.base_model);
  o.base = base ? &*base : nullptr;
  OffsetsFitSummary summary;
  const FitArtifact fit = FitOffsets(o, plateaus, &summary);
  WriteFit(fit, a.output);
  std::string text = summary.BriefReport();
  text.insert(std::min(text.find('\n'), text.size()), " (" + profile_note + ") -> " + a.output);
  PrintSummary(text);
}

void Run(const FitArgs& a) {
  FitStageOptions options = a.options;
  if (a.mode == "known") {
    options.mode = FitStageOptions::Mode::kKnownOrientation;
  } else if (a.mode == "reference-free") {
    options.mode = FitStageOptions::Mode::kReferenceFree;
  } else if (a.mode != "offsets") {
    throw Error(ErrorKind::kUsage, "--mode must be known, reference-free or offsets");
  }
  if (!a.base_model.empty() && a.mode != "offsets") {
    throw Error(ErrorKind::kUsage, "--base-model needs --mode offsets");
  }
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
  if (!ParseRobustLossName(a.robust, &options.estimator.robust.type)) {
    throw Error(ErrorKind::kUsage, "--robust must be none, huber or cauchy");
  }
  const std::map<std::string, StaticFitOptions::LeverArm> lever_arms = {
      {"auto", StaticFitOptions::LeverArm::kAuto},
      {"estimate", StaticFitOptions::LeverArm::kEstimate},
      {"exclude", StaticFitOptions::LeverArm::kExclude},
      {"ignore", StaticFitOptions::LeverArm::kIgnore}};
  options.estimator.lever_arm = lever_arms.at(a.lever_arm);
  if (a.no_g_sensitivity) options.estimator.g_sensitivity = StaticFitOptions::GSensitivity::kOff;
  if (a.gravity > 0) options.gravity_mps2 = a.gravity;
  if (a.latitude_deg < 1000) options.gravity_mps2 = NormalGravity(a.latitude_deg, a.height_m);

  const PlateausArtifact plateaus = ReadPlateaus(a.plateaus);
  // Sensor profile: nominal model ("before calibration", bounds, the
  // reference-free gyroscope's start) and the noise of the Cramer-Rao bound.
  const std::string profile_name = a.profile.empty() ? plateaus.sensor_profile : a.profile;
  std::string profile_note = "no sensor profile";
  if (!a.no_profile && !profile_name.empty()) {
    const SensorProfile profile =
        LoadProfile(profile_name, a.profiles_dir.empty() ? DefaultProfilesDir() : a.profiles_dir);
    const double g = options.gravity_mps2 > 0 ? options.gravity_mps2 : plateaus.gravity_mps2;
    std::array<double, 2> unit_per_si{};
    for (Sensor s : kSensors) {
      const std::string& unit = plateaus.units[static_cast<int>(s)];
      if (unit == "counts") continue;
      unit_per_si[static_cast<int>(s)] = ingest::SiToUnit(unit, s == Sensor::kAccel, g);
      if (!(unit_per_si[static_cast<int>(s)] > 0)) {
        throw Error(
            ErrorKind::kInput,
            std::string("unknown ") + SensorName(s) + " unit '" + unit + "' in " + a.plateaus,
            "re-run ingest with a known unit or pass --no-profile");
      }
    }
    SetFromProfile(profile, unit_per_si, plateaus.summary.rate_hz, a.bias_bound_factor, &options);
    if (a.crb_noise == "pooled") options.noise_sample_cov = {};
    profile_note = "profile " + profile.name;
  }
  if (a.mode == "offsets") {
    RunOffsets(a, plateaus, options, profile_note);
    return;
  }
  FitStageSummary summary;
  const FitArtifact fit = FitPlateaus(options, plateaus, &summary);
  if (a.strict && summary.not_converged + summary.not_determined > 0) {
    throw Error(ErrorKind::kNumerical,
                std::to_string(summary.not_converged) + " plateau fits did not converge and " +
                    std::to_string(summary.not_determined) + " are not determined by their poses",
                "inspect the plateaus or drop --strict to record them as not converged / not "
                "determined");
  }
  WriteFit(fit, a.output);
  // The profile and the output on the summary's first line, before its
  // notes and warnings.
  std::string text = summary.BriefReport();
  text.insert(std::min(text.find('\n'), text.size()), " (" + profile_note + ") -> " + a.output);
  PrintSummary(text);
}

}  // namespace

void AddFitCommand(CLI::App& app) {
  auto args = std::make_shared<FitArgs>();
  CLI::App* cmd = app.add_subcommand(
      "fit", "Fit the 12 parameters of each sensor per temperature plateau (Ipopt, paper eq. 6)");
  cmd->add_option("plateaus", args->plateaus, "plateaus.json written by `chambercal ingest`")
      ->required();
  cmd->add_option("-o,--output", args->output, "fit.json to write")->required();
  cmd->add_option("--mode", args->mode,
                  "known: poses with known up vector and rate (pose plan, paper eq. 6); "
                  "reference-free: static intervals of unknown orientation and the motion "
                  "between them (gravity norm for the accelerometer, gyroscope integration "
                  "between static poses; Tedaldi et al. 2014); offsets: a log held still in "
                  "one orientation through a temperature ramp (PX4's or ArduPilot's thermal "
                  "calibration; ingest --ramp-bin-c W --ramp-split-runs): per bin the gyroscope "
                  "offset (absolute, the rate being zero) and the accelerometer offset's drift, "
                  "scales and misalignments held at --base-model's or the profile's nominal "
                  "(not calibrated)")
      ->check(CLI::IsMember({"known", "reference-free", "offsets"}))
      ->capture_default_str();
  cmd->add_option("--base-model", args->base_model,
                  "--mode offsets: model.json of an earlier full calibration of the unit, whose "
                  "scales and misalignments (at each bin's temperature) the offsets are fitted "
                  "against; pass it to thermal --base-model too");
  cmd->add_option("--split", args->split,
                  "train/test split of the pose ids: all (train on every pose; the test error is "
                  "cross-validated, leave one pose out), even-odd (train even ids, test odd "
                  "ids: the paper's 14/13 of the 27-pose plan), explicit (see --test-poses); "
                  "reference-free: ids of unmatched static intervals are their indices, and a "
                  "motion belongs to the pose it ends at")
      ->capture_default_str();
  cmd->add_option("--test-poses", args->test_poses,
                  "pose ids held out for testing (--split explicit)");
  cmd->add_option("--weighting", args->weighting,
                  "noise covariance of the pose means: pooled (over the plateau) or per-pose")
      ->check(CLI::IsMember({"pooled", "per-pose"}))
      ->capture_default_str();
  cmd->add_option("--robust", args->robust,
                  "robust loss over pose residuals (IRLS): none, huber or cauchy")
      ->check(CLI::IsMember({"none", "huber", "cauchy"}))
      ->capture_default_str();
  cmd->add_option("--lever-arm", args->lever_arm,
                  "known orientation: the accelerometer's offset r from the rate-table axis, "
                  "whose centripetal specific force w x (w x r) spinning poses see: estimate "
                  "(fit r with the 12 parameters; needs spins about two non-parallel axes), "
                  "exclude (leave spinning poses out of the accelerometer fit), ignore (r = 0, "
                  "the paper's model), auto (estimate when the spins determine r, else exclude)")
      ->check(CLI::IsMember({"auto", "estimate", "exclude", "ignore"}))
      ->capture_default_str();
  cmd->add_flag("--no-g-sensitivity", args->no_g_sensitivity,
                "known orientation: take the gyroscope's g-sensitivity K_g (offset per m/s^2 of "
                "specific force) as zero, the paper's 12-parameter model; by default K_g is "
                "estimated when the static poses' up vectors span 3-D (reference-free mode "
                "never estimates it)");
  cmd->add_option("--robust-scale", args->options.estimator.robust.scale_sigma,
                  "robust loss scale [standard deviations of a pose residual]")
      ->capture_default_str();
  cmd->add_option("--outlier-sigma", args->options.estimator.robust.outlier_threshold_sigma,
                  "list a pose as an outlier in fit.json when its residual exceeds this many "
                  "standard deviations")
      ->capture_default_str();
  cmd->add_option("--profile", args->profile,
                  "sensor profile name or JSON path (default: the one ingest recorded): nominal "
                  "sensitivity and offset (bounds, 'before calibration', the reference-free "
                  "gyroscope's start) and noise density (Cramer-Rao bound)");
  cmd->add_option("--profiles-dir", args->profiles_dir, "folder of sensor profiles");
  cmd->add_flag("--no-profile", args->no_profile,
                "ignore the sensor profile (no bounds on k, bound from the pooled noise)");
  cmd->add_option("--crb-noise", args->crb_noise,
                  "noise of the Cramer-Rao bound: profile (noise density x sqrt(rate), plus 1/12 "
                  "count^2 rounding for counts) or pooled (the poses' own sample covariance)")
      ->check(CLI::IsMember({"profile", "pooled"}))
      ->capture_default_str();
  cmd->add_option("--bias-bound", args->bias_bound_factor,
                  "bound each offset to this many times the profile's typical zero offset around "
                  "the nominal one (0: unbounded)")
      ->capture_default_str();
  cmd->add_option("--gravity", args->gravity,
                  "local gravity [m/s^2]; default: the value ingest recorded");
  cmd->add_option("--latitude-deg", args->latitude_deg,
                  "site latitude for WGS84 normal gravity (with --height-m)");
  cmd->add_option("--height-m", args->height_m, "site ellipsoidal height [m]")
      ->capture_default_str();
  cmd->add_option("--max-alpha-rad", args->options.estimator.max_alpha_rad,
                  "bound on every misalignment angle [rad]")
      ->capture_default_str();
  cmd->add_option("--sensitivity-bound", args->options.estimator.sensitivity_bound_fraction,
                  "bound on each sensitivity as a fraction of the profile's nominal value")
      ->capture_default_str();
  cmd->add_option("--reweight-passes", args->options.reference_free.reweight_passes,
                  "reference-free: passes re-evaluating the noise weights at the estimate")
      ->capture_default_str();
  cmd->add_option("--joint", args->options.reference_free.joint,
                  "reference-free: refine both sensors and the gravity directions in one problem "
                  "after the sequential fit (true/false)")
      ->capture_default_str();
  cmd->add_option("--max-iterations", args->options.estimator.solver.max_iterations,
                  "Ipopt iteration limit per solve")
      ->capture_default_str();
  cmd->add_option("--tolerance", args->options.estimator.solver.tolerance,
                  "Ipopt tol: scaled optimality error at convergence")
      ->capture_default_str();
  cmd->add_option("--ipopt-log", args->options.estimator.solver.log_file,
                  "write Ipopt's iteration log of the last solve to this file");
  cmd->add_flag("--check-derivatives", args->options.estimator.solver.check_derivatives,
                "compare the analytic Jacobian with finite differences before each solve (the "
                "summary counts mismatching entries)");
  cmd->add_flag("--no-nonlinearity-check{false}", args->options.check_nonlinearity,
                "known orientation: do not estimate the second-order scale term per axis (the "
                "nonlinearity check; the delivered model is linear either way)");
  cmd->add_flag("--strict", args->strict,
                "fail (exit 5, no output) when any plateau fit does not converge or a sensor is not "
                "determined by its poses; by default such fits are written with converged=false "
                "and their status (not_determined: with the reason), the other sensor fitted");
  cmd->callback([args] { Run(*args); });
}

}  // namespace chambercal::app
