// `chambercal export model.json --format px4|ardupilot|header|json -o FILE`:
// the temperature model in a firmware's format (thermal/export.h).
#include <cmath>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "app/commands.h"
#include "app/thermal_commands.h"
#include "core/artifacts.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "thermal/export.h"
#include "thermal/kalibr_export.h"

namespace chambercal::app {
namespace {

struct ExportArgs {
  std::vector<std::string> models;  // several: px4 instances 0..2
  std::string output;
  std::string format;
  ExportOptions options;
  bool ardupilot_instance_given = false;
  double cal_temp_c = std::numeric_limits<double>::quiet_NaN();
  std::vector<std::string> plateaus;  // one per model
  KalibrOptions kalibr;
};

// --format kalibr: the noise of a plateau (plateaus.json) in the model's SI scale.
void RunKalibr(const ExportArgs& a) {
  if (a.plateaus.size() != 1 || a.models.size() != 1) {
    throw Error(ErrorKind::kUsage, "--format kalibr needs one model and its Allan analysis",
                "pass one model.json and --plateaus plateaus.json (the ingest output the model "
                "was fitted from)");
  }
  const ThermalModel model = ReadModel(a.models[0]);
  const KalibrNoise noise = ComputeKalibrNoise(ReadPlateaus(a.plateaus[0]), model, a.kalibr);
  WriteKalibr(noise, model.unit_id, a.kalibr, a.output);
  PrintSummary("kalibr: plateau " + std::to_string(noise.plateau) + "\n  -> " + a.output);
}

// The device ids ingest read from the log (a PX4 ULog's device_id, an
// ArduPilot DataFlash log's INS_ACC*_ID / INS_GYR*_ID) where --px4-accel-id
// / --px4-gyro-id are not given, and the DataFlash IMU instance as
// INS_TCAL<n> where --ardupilot-instance is not.
void UseDeviceIds(const PlateausArtifact& plateaus, const ThermalModel& model,
                  const std::string& path, bool ardupilot_instance_given, ExportOptions* o) {
  if (plateaus.unit_id != model.unit_id) {
    throw Error(ErrorKind::kUsage,
                path + " is unit '" + plateaus.unit_id + "', the model unit '" + model.unit_id + "'",
                "pass the plateaus.json the model was made from");
  }
  for (int s = 0; s < 2; ++s) {
    if (o->px4_device_id[s] == 0) o->px4_device_id[s] = plateaus.device_ids[s];
    o->ardupilot_device_id[s] = plateaus.device_ids[s];
  }
  if (o->format != ExportFormat::kArduPilot || ardupilot_instance_given ||
      plateaus.imu_instance < 0) {
    return;
  }
  if (plateaus.imu_instance > 2) {
    throw Error(ErrorKind::kUsage,
                path + " is IMU instance " + std::to_string(plateaus.imu_instance) +
                    "; ArduPilot's INS_TCAL1..3 calibrate instances 0..2",
                "pass --ardupilot-instance 1..3");
  }
  o->ardupilot_instance = plateaus.imu_instance + 1;
}

// Several models: PX4 instances 0..2 in one parameter file.
void RunPx4Instances(const ExportArgs& a, const ExportOptions& o) {
  if (o.format != ExportFormat::kPx4 || o.px4_instance != 0 || o.px4_device_id[0] != 0 ||
      o.px4_device_id[1] != 0) {
    throw Error(ErrorKind::kUsage,
                "several models go into one PX4 file only, as instances 0.. in their order",
                "pass --format px4 without --px4-instance / --px4-*-id (the ids come from "
                "--plateaus, one per model)");
  }
  std::vector<ThermalModel> models;
  std::vector<ExportOptions> options(a.models.size(), o);
  for (size_t n = 0; n < a.models.size(); ++n) {
    models.push_back(ReadModel(a.models[n]));
    if (!a.plateaus.empty()) {
      UseDeviceIds(ReadPlateaus(a.plateaus[n]), models[n], a.plateaus[n], false, &options[n]);
    }
  }
  std::vector<ExportSummary> summaries;
  WriteFileAtomic(a.output, FormatPx4Instances(models, options, &summaries));
  for (size_t n = 0; n < models.size(); ++n) {
    PrintSummary("TC_A" + std::to_string(n) + " / TC_G" + std::to_string(n) + ": unit " +
                 models[n].unit_id + "\n" + summaries[n].BriefReport());
  }
  PrintSummary("  -> " + a.output);
}

void Run(const ExportArgs& a) {
  for (const std::string& m : a.models) RequireDeterminedSensors(ReadModel(m), m, "export");
  if (a.format == "kalibr") return RunKalibr(a);
  ExportOptions o = a.options;
  if (!ParseExportFormat(a.format, &o.format)) {
    throw Error(ErrorKind::kUsage, "unknown export format '" + a.format + "'",
                "pass --format px4, ardupilot, header or json");
  }
  o.cal_temp_c = a.cal_temp_c;
  if (!a.plateaus.empty() && a.plateaus.size() != a.models.size()) {
    throw Error(ErrorKind::kUsage,
                std::to_string(a.models.size()) + " models and " +
                    std::to_string(a.plateaus.size()) + " --plateaus",
                "pass one --plateaus per model, in the same order");
  }
  if (a.models.size() > 1) return RunPx4Instances(a, o);
  const ThermalModel model = ReadModel(a.models[0]);
  if (!a.plateaus.empty()) {
    UseDeviceIds(ReadPlateaus(a.plateaus[0]), model, a.plateaus[0], a.ardupilot_instance_given, &o);
  }
  ExportSummary summary;
  WriteExport(model, o, a.output, &summary);
  PrintSummary(summary.BriefReport() + "\n  -> " + a.output);
}

}  // namespace

void AddExportCommand(CLI::App& app) {
  auto args = std::make_shared<ExportArgs>();
  CLI::App* cmd = app.add_subcommand(
      "export",
      "Write the temperature model for firmware: PX4 (TC_A*/TC_G* parameter file), ArduPilot\n"
      "  (INS_TCAL* parameters), a C header with the full model, or JSON. For PX4 and ArduPilot\n"
      "  the error the format leaves (cubic offsets only, no scale/misalignment drift) is\n"
      "  printed in mg and deg/s. A model with a sensor not determined is refused (exit 3).");
  cmd->add_option("model", args->models,
                  "model.json written by `chambercal thermal`; px4: up to three, written as "
                  "TC_A0..2 / TC_G0..2 into one file in their order")
      ->required();
  cmd->add_option("-o,--output", args->output, "file to write")->required();
  cmd->add_option("--format", args->format, "px4, ardupilot, header, json or kalibr (imu.yaml)")
      ->required()
      ->check(CLI::IsMember({"px4", "ardupilot", "header", "json", "kalibr"}));
  cmd->add_option("--plateaus", args->plateaus,
                  "plateaus.json of the model (one per model): kalibr: its Allan analysis; "
                  "px4: the device ids ingest read from the log (TC_A<n>_ID / TC_G<n>_ID, unless "
                  "--px4-*-id); ardupilot: a DataFlash log's IMU instance (INS_TCAL<n>, unless "
                  "--ardupilot-instance) and device ids (named in a comment)")
      ->allow_extra_args(false);
  cmd->add_option("--temp-c", args->kalibr.temp_c,
                  "kalibr: use the plateau nearest to this temperature [degC]")
      ->capture_default_str();
  cmd->add_option("--rostopic", args->kalibr.rostopic, "kalibr: the IMU topic of the bag")
      ->capture_default_str();
  cmd->add_option("--accel-counts-per-si", args->options.counts_per_si[0],
                  "firmware driver's accelerometer scale [LSB per m/s^2] (count models; e.g. "
                  "26.105 for 256 LSB/g)");
  cmd->add_option("--gyro-counts-per-si", args->options.counts_per_si[1],
                  "firmware driver's gyroscope scale [LSB per rad/s] (count models; e.g. 823.6 "
                  "for 14.375 LSB/(deg/s))");
  cmd->add_option("--px4-instance", args->options.px4_instance, "PX4 TC_A<n>/TC_G<n> instance")
      ->check(CLI::Range(0, 2))
      ->capture_default_str();
  cmd->add_option("--px4-accel-id", args->options.px4_device_id[0],
                  "PX4 accelerometer device id (TC_A<n>_ID)");
  cmd->add_option("--px4-gyro-id", args->options.px4_device_id[1],
                  "PX4 gyroscope device id (TC_G<n>_ID)");
  cmd->add_option("--ardupilot-instance", args->options.ardupilot_instance,
                  "ArduPilot IMU instance (INS_TCAL<n>)")
      ->check(CLI::Range(1, 3))
      ->capture_default_str();
  cmd->add_option("--cal-temp-c", args->cal_temp_c,
                  "temperature of the firmware's own static calibration, for the printed "
                  "residual (default: the model's t_ref)");
  cmd->add_option("--rate-dps", args->options.rate_dps,
                  "gyroscope input magnitude of the printed residual [deg/s]")
      ->capture_default_str();
  cmd->add_option("--c-prefix", args->options.c_prefix, "identifier prefix of the C header")
      ->capture_default_str();
  cmd->callback([args, cmd] {
    args->ardupilot_instance_given = cmd->count("--ardupilot-instance") > 0;
    Run(*args);
  });
}

}  // namespace chambercal::app
