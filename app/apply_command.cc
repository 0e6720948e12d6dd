// `chambercal apply model.json LOG -o compensated.csv`: a log compensated with
// the temperature model, in SI units (thermal/apply.h), read with ingest's
// streaming reader (chambercal log v1, gzip detected by its magic bytes).
#include <chrono>
#include <cstdio>
#include <memory>

#include "app/commands.h"
#include "app/thermal_commands.h"
#include "core/artifacts.h"
#include "core/error.h"
#include "core/text_util.h"
#include "ingest/log_reader.h"
#include "thermal/apply.h"

namespace chambercal::app {
namespace {

struct ApplyArgs {
  std::string model;
  std::string log;
  std::string output;
  bool refuse_outside_range = false;
};

void Run(const ApplyArgs& a) {
  const auto t0 = std::chrono::steady_clock::now();
  const ThermalModel model = ReadModel(a.model);
  ingest::LogReaderOptions ro;  // chambercal log v1
  ingest::LogReader reader(a.log, ro);
  const ingest::LogHeader& h = reader.header();
  using ingest::Field;
  CompensatedLogWriter writer(model, a.output, h.metadata, a.log, h.Has(Field::kPose),
                              h.Has(Field::kChamberC));
  const bool progress = StderrIsTerminal();
  long long next_progress = 1000000;
  while (const ingest::RowBatch* batch = reader.Next()) {
    for (const ingest::LogRow& r : batch->rows) {
      const bool clamped = writer.Add(r.t, r.temp_c, Eigen::Vector3d(r.v[0], r.v[1], r.v[2]),
                                      Eigen::Vector3d(r.v[3], r.v[4], r.v[5]), r.pose, r.chamber_c);
      if (clamped && a.refuse_outside_range) {
        reader.ThrowAt(*batch, r, Field::kTempC,
                       "temp_c " + FormatDouble(r.temp_c) + " is outside the model's range " +
                           FormatDouble(model.t_min_c) + " .. " + FormatDouble(model.t_max_c) +
                           " degC",
                       "drop --refuse-outside-range to clamp and flag such rows");
      }
    }
    if (progress && writer.summary().rows >= next_progress) {
      std::fprintf(stderr, "\rapply: %lld rows, %.1f MB read", writer.summary().rows,
                   static_cast<double>(reader.BytesConsumed()) / 1e6);
      next_progress += 1000000;
    }
  }
  writer.Commit();
  if (progress) std::fputc('\n', stderr);
  ApplySummary s = writer.summary();
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  PrintSummary(s.BriefReport());
}

}  // namespace

void AddApplyCommand(CLI::App& app) {
  auto args = std::make_shared<ApplyArgs>();
  CLI::App* cmd = app.add_subcommand(
      "apply",
      "Compensate a chambercal log v1 with model.json: ax..gz become calibrated values in the\n"
      "  platform frame (m/s^2, rad/s), with a `clamped` column (1 where temp_c was outside the\n"
      "  model's range and the nearest end of the range was used). Streams the log (plain or\n"
      "  gzip); the output is written atomically.");
  cmd->add_option("model", args->model, "model.json written by `chambercal thermal`")->required();
  cmd->add_option("log", args->log, "chambercal log v1 (CSV, optionally gzip)")->required();
  cmd->add_option("-o,--output", args->output, "compensated CSV to write")->required();
  cmd->add_flag("--refuse-outside-range", args->refuse_outside_range,
                "fail on a row outside the model's temperature range instead of clamping");
  cmd->callback([args] { Run(*args); });
}

}  // namespace chambercal::app
