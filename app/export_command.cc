// `chambercal export model.json --format px4|ardupilot|header|json -o FILE`:
// the temperature model in a firmware's format (thermal/export.h).
#include <cmath>
#include <limits>
#include <memory>

#include "app/commands.h"
#include "app/thermal_commands.h"
#include "core/artifacts.h"
#include "core/error.h"
#include "thermal/export.h"
#include "thermal/kalibr_export.h"

namespace chambercal::app {
namespace {

struct ExportArgs {
  std::string model;
  std::string output;
  std::string format;
  ExportOptions options;
  double cal_temp_c = std::numeric_limits<double>::quiet_NaN();
  std::string plateaus;  // kalibr
  KalibrOptions kalibr;
};

// --format kalibr: the noise of a plateau (plateaus.json) in the model's SI scale.
void RunKalibr(const ExportArgs& a) {
  if (a.plateaus.empty()) {
    throw Error(ErrorKind::kUsage, "--format kalibr needs the Allan analysis",
                "pass --plateaus plateaus.json (the ingest output the model was fitted from)");
  }
  const ThermalModel model = ReadModel(a.model);
  const KalibrNoise noise = ComputeKalibrNoise(ReadPlateaus(a.plateaus), model, a.kalibr);
  WriteKalibr(noise, model.unit_id, a.kalibr, a.output);
  PrintSummary("kalibr: plateau " + std::to_string(noise.plateau) + "\n  -> " + a.output);
}

// The device ids ingest read from the log (a PX4 ULog's device_id) where
// --px4-accel-id / --px4-gyro-id are not given.
void UseDeviceIds(const PlateausArtifact& plateaus, const ThermalModel& model,
                  const std::string& path, ExportOptions* o) {
  if (plateaus.unit_id != model.unit_id) {
    throw Error(ErrorKind::kUsage,
                path + " is unit '" + plateaus.unit_id + "', the model unit '" + model.unit_id + "'",
                "pass the plateaus.json the model was made from");
  }
  for (int s = 0; s < 2; ++s) {
    if (o->px4_device_id[s] == 0) o->px4_device_id[s] = plateaus.device_ids[s];
  }
}

void Run(const ExportArgs& a) {
  RequireDeterminedSensors(ReadModel(a.model), a.model, "export");
  if (a.format == "kalibr") return RunKalibr(a);
  ExportOptions o = a.options;
  if (!ParseExportFormat(a.format, &o.format)) {
    throw Error(ErrorKind::kUsage, "unknown export format '" + a.format + "'",
                "pass --format px4, ardupilot, header or json");
  }
  o.cal_temp_c = a.cal_temp_c;
  const ThermalModel model = ReadModel(a.model);
  if (!a.plateaus.empty()) UseDeviceIds(ReadPlateaus(a.plateaus), model, a.plateaus, &o);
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
  cmd->add_option("model", args->model, "model.json written by `chambercal thermal`")->required();
  cmd->add_option("-o,--output", args->output, "file to write")->required();
  cmd->add_option("--format", args->format, "px4, ardupilot, header, json or kalibr (imu.yaml)")
      ->required()
      ->check(CLI::IsMember({"px4", "ardupilot", "header", "json", "kalibr"}));
  cmd->add_option("--plateaus", args->plateaus,
                  "plateaus.json of the model: kalibr: its Allan analysis; px4: the device ids "
                  "ingest read from the log (TC_A<n>_ID / TC_G<n>_ID, unless --px4-*-id)");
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
  cmd->callback([args] { Run(*args); });
}

}  // namespace chambercal::app
