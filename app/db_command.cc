// `chambercal db add|list|history|latest|fleet --db FILE`: the calibration
// records of a fleet in SQLite (db/calibration_db.h).
#include <cmath>
#include <cstdio>
#include <ctime>
#include <memory>
#include <optional>

#include "app/commands.h"
#include "core/artifacts.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "core/profile.h"
#include "core/text_util.h"
#include "db/calibration_db.h"
#include "report/fleet.h"
#include "report/limits.h"
#include "report/quantities.h"

namespace chambercal::app {
namespace {

struct DbArgs {
  std::string db;
  // add
  std::string model, fit, plateaus, date, accel_id, gyro_id;
  // latest, history
  std::string unit, at, model_out;
  // add (verdict), fleet
  std::string out;
  report::FleetOptions fleet;
};

std::string NowUtc() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

// PASS/FAIL with the limits the fleet summary uses: --limits, else the
// profile's defaults, else the sensor class's.
db::Verdict UnitVerdict(const DbArgs& a, const ThermalModel& model, const FitArtifact* fit,
                        const PlateausArtifact* plateaus, const std::string& profile_name) {
  std::optional<SensorProfile> profile;
  if (!profile_name.empty()) {
    const std::string& dir = a.fleet.profiles_dir;
    profile = LoadProfile(profile_name, dir.empty() ? DefaultProfilesDir() : dir);
  }
  const report::Limits limits = !a.fleet.limits_path.empty()
                                    ? report::ReadLimits(a.fleet.limits_path)
                                : profile ? report::DefaultLimits(profile->name, &*profile)
                                          : report::DefaultLimitsForClass(a.fleet.sensor_class);
  report::QuantityOptions q;
  if (profile) {
    for (Sensor s : kSensors) q.zero_counts[static_cast<int>(s)] = profile->Channel(s).zero_counts;
  }
  const auto checks =
      report::EvaluateLimits(limits, report::ComputeQuantities(model, fit, plateaus, q));
  return report::Passed(checks) ? db::Verdict::kPass : db::Verdict::kFail;
}

void Add(const DbArgs& a) {
  const std::string bytes = ReadFile(a.model);
  const ThermalModel model = ParseModel(bytes, a.model);
  RequireDeterminedSensors(model, a.model, "the calibration record");
  std::optional<FitArtifact> fit;
  if (!a.fit.empty()) fit = ReadFit(a.fit);
  std::optional<PlateausArtifact> plateaus;
  if (!a.plateaus.empty()) plateaus = ReadPlateaus(a.plateaus);
  db::CalibrationRecord r;
  r.unit_id = model.unit_id;
  r.accel_device_id = a.accel_id;
  r.gyro_device_id = a.gyro_id;
  r.date = a.date.empty() ? NowUtc() : a.date;
  r.profile = !a.fleet.sensor_profile.empty() ? a.fleet.sensor_profile
              : plateaus                      ? plateaus->sensor_profile
                                              : "";
  r.method = ModelMethodName(model.method);
  r.verdict =
      UnitVerdict(a, model, fit ? &*fit : nullptr, plateaus ? &*plateaus : nullptr, r.profile);
  r.t_ref_c = model.t_ref_c;
  r.t_min_c = model.t_min_c;
  r.t_max_c = model.t_max_c;
  r.source = a.model;
  for (Sensor s : kSensors) {
    for (int i = 0; i < kNumParams; ++i) {
      const ParamPolynomial& p = model.params[static_cast<int>(s)][i];
      r.figures.push_back(
          {std::string(SensorName(s)) + "." + ParamNames()[i], p.Evaluate(0), p.StdDev(0)});
    }
  }
  bool added = false;
  db::CalibrationDb db(a.db);
  const long long id = db.Add(r, bytes, &added);
  PrintSummary("db: " + std::string(added ? "added" : "already recorded") + " calibration " +
               std::to_string(id) + " of " + r.unit_id + " (" + db::VerdictName(r.verdict) +
               ") -> " + a.db);
}

void PrintRecordLine(const db::CalibrationRecord& r) {
  std::printf("%lld\t%s\t%s\t%s\t%s\t%s\t%.12s\t%s\n", r.id, r.unit_id.c_str(), r.date.c_str(),
              db::VerdictName(r.verdict), r.method.c_str(),
              r.profile.empty() ? "-" : r.profile.c_str(), r.model_sha256.c_str(),
              r.source.c_str());
}

void List(const DbArgs& a) {
  db::CalibrationDb db(a.db);
  std::printf("id\tunit\tdate\tverdict\tmethod\tprofile\tsha256\tsource\n");
  for (const auto& r : db.List(a.unit)) PrintRecordLine(r);
}

void History(const DbArgs& a) {
  db::CalibrationDb db(a.db);
  const auto cals = db.List(a.unit, true);
  if (cals.empty()) {
    throw Error(ErrorKind::kInput, a.db + ": no calibration of unit '" + a.unit + "'");
  }
  std::printf("calibrations of %s (oldest first):\n", a.unit.c_str());
  for (const auto& r : cals) PrintRecordLine(r);
  std::printf("\nfigure");
  for (size_t c = 0; c < cals.size(); ++c) std::printf("\t#%lld", cals[c].id);
  std::printf("\tchange\tz\n");
  for (const db::FigureHistory& h : db::History(cals)) {
    std::printf("%s", h.name.c_str());
    for (double v : h.values) std::printf("\t%.6g", v);
    std::printf("\t%+.3g\t%+.2f\n", h.change, h.z);
  }
}

void Latest(const DbArgs& a) {
  db::CalibrationDb db(a.db);
  const std::string at = db::NormalizeDate(a.at.empty() ? NowUtc() : a.at, true);
  const auto r = db.Latest(a.unit, at);
  if (!r) {
    throw Error(ErrorKind::kInput,
                a.db + ": unit '" + a.unit + "' has no calibration at or before " + at);
  }
  PrintRecordLine(*r);
  for (const db::Figure& f : r->figures) {
    std::printf("  %s = %.9g +- %.3g\n", f.name.c_str(), f.value, f.std_dev);
  }
  if (!a.model_out.empty()) WriteFileAtomic(a.model_out, db.ModelBytes(r->model_sha256));
}

void Fleet(const DbArgs& a) {
  db::CalibrationDb db(a.db);
  const std::string at = db::NormalizeDate(a.at.empty() ? NowUtc() : a.at, true);
  std::vector<report::FleetUnit> units;
  for (const auto& r : db.LatestOfEachUnit(at)) {
    report::FleetUnit u;
    u.model_path = r.source;
    u.model = ParseModel(db.ModelBytes(r.model_sha256), a.db + ":" + r.model_sha256);
    units.push_back(std::move(u));
  }
  if (units.empty()) throw Error(ErrorKind::kInput, a.db + ": no calibration at or before " + at);
  PrintSummary(report::WriteFleetReport(a.fleet, units, a.out).BriefReport());
}

void AddLimitOptions(CLI::App* cmd, DbArgs* a) {
  cmd->add_option("--limits", a->fleet.limits_path, "limits JSON (report/limits.h)");
  cmd->add_option("--profile", a->fleet.sensor_profile, "sensor profile (default limits)");
  cmd->add_option("--profiles-dir", a->fleet.profiles_dir, "folder of sensor profiles");
  cmd->add_option("--sensor-class", a->fleet.sensor_class,
                  "class of the default limits without --limits/--profile")
      ->capture_default_str()
      ->check(CLI::IsMember({"consumer", "industrial", "tactical"}));
}

}  // namespace

void AddDbCommand(CLI::App& app) {
  auto a = std::make_shared<DbArgs>();
  CLI::App* cmd = app.add_subcommand(
      "db", "calibration records in SQLite: add, list, history (aging), latest, fleet");
  cmd->require_subcommand(1);
  auto sub = [&](const char* name, const char* help, void (*run)(const DbArgs&)) {
    CLI::App* s = cmd->add_subcommand(name, help);
    s->add_option("--db", a->db, "the database file (created when missing)")->required();
    s->callback([a, run] { run(*a); });
    return s;
  };
  CLI::App* add = sub("add", "record a calibration (its model.json, PASS/FAIL, key figures)", Add);
  add->add_option("model", a->model, "model.json of the calibration")->required();
  add->add_option("--fit", a->fit, "its fit.json (more checks for PASS/FAIL)");
  add->add_option("--plateaus", a->plateaus, "its plateaus.json (profile, noise checks)");
  add->add_option("--date", a->date, "calibration date, YYYY-MM-DD[THH:MM:SSZ] (default: now)");
  add->add_option("--accel-id", a->accel_id, "accelerometer device id");
  add->add_option("--gyro-id", a->gyro_id, "gyroscope device id");
  AddLimitOptions(add, a.get());
  CLI::App* list = sub("list", "list the calibrations (tab separated)", List);
  list->add_option("--unit", a->unit, "only this unit");
  CLI::App* history = sub("history", "how a unit's parameters moved across calibrations", History);
  history->add_option("unit", a->unit, "unit id")->required();
  CLI::App* latest = sub("latest", "the calibration of a unit in force at a date", Latest);
  latest->add_option("unit", a->unit, "unit id")->required();
  latest->add_option("--at", a->at,
                     "date, YYYY-MM-DD (its end) or YYYY-MM-DDTHH:MM:SSZ "
                     "(default: now)");
  latest->add_option("-o,--model-out", a->model_out, "write its model.json here");
  CLI::App* fleet = sub("fleet", "fleet summary of the latest calibration of each unit", Fleet);
  fleet->add_option("--at", a->at, "date the calibrations are in force (default: now)");
  fleet->add_option("-o,--output", a->out, "output folder (replaced atomically)")->required();
  fleet->add_flag_function(
      "--no-pdf", [a](int64_t) { a->fleet.write_pdf = false; }, "no fleet.pdf");
  AddLimitOptions(fleet, a.get());
  AddFleetOutlierOptions(fleet, &a->fleet);
}

}  // namespace chambercal::app
