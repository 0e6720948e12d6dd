#include "thermal/apply.h"

#include <algorithm>
#include <sstream>

#include "core/error.h"
#include "core/text_util.h"

namespace chambercal {

std::string ApplySummary::BriefReport() const {
  std::ostringstream s;
  s << "apply: " << rows << " rows compensated";
  if (rows > 0) s << ", temp_c " << temp_min_c << " .. " << temp_max_c;
  s << ", " << clamped_rows << " clamped (outside the model's range), " << seconds << " s";
  if (!output.empty()) s << " -> " << output;
  return s.str();
}

CompensatedLogWriter::CompensatedLogWriter(const ThermalModel& model, const std::string& out_path,
                                           const std::map<std::string, std::string>& metadata,
                                           const std::string& source, bool has_pose,
                                           bool has_chamber)
    : comp_(model),
      out_(out_path),
      source_(source),
      has_pose_(has_pose),
      has_chamber_(has_chamber) {
  summary_.output = out_path;
  for (Sensor s : kSensors) {
    const auto it = metadata.find(std::string(SensorName(s)) + "_unit");
    if (it != metadata.end() && it->second != model.units[static_cast<int>(s)]) {
      ThrowInput({source, 0, 0},
                 "the log's " + it->first + " is '" + it->second + "' but the model is for '" +
                     model.units[static_cast<int>(s)] + "'",
                 "compensate a log of the unit and output mode the model was made from");
    }
  }
  std::string pre = "# format: chambercal-log/1\n";
  for (const auto& [k, v] : metadata) {
    if (k == "format" || k == "accel_unit" || k == "gyro_unit") continue;
    pre += "# " + OneLine(k) + ": " + OneLine(v) + "\n";
  }
  // A sensor the model does not determine keeps its raw values and units,
  // marked uncalibrated.
  constexpr const char* kSiUnit[] = {"m/s^2", "rad/s"};
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    pre += "# " + std::string(SensorName(s)) +
           "_unit: " + (model.Determined(s) ? kSiUnit[si] : OneLine(model.units[si])) + "\n";
  }
  for (Sensor s : kSensors) {
    if (model.Determined(s)) continue;
    pre += "# uncalibrated: " + std::string(SensorName(s)) +
           " (raw values passed through; the model does not determine it: " +
           OneLine(model.not_determined_reason[static_cast<int>(s)]) + ")\n";
  }
  // The model's text on the comment's line: a line break in it would put a
  // line of its own (a header, rows) into the log.
  pre += "# compensated: chambercal apply with the " + std::string(ModelMethodName(model.method)) +
         " model of unit " + OneLine(model.unit_id) + ", valid " + FormatDouble(model.t_min_c) +
         " .. " + FormatDouble(model.t_max_c) +
         " degC; clamped = 1 where temp_c was outside it and its nearest end was used\n";
  pre += "t,temp_c,ax,ay,az,gx,gy,gz";
  if (has_pose_) pre += ",pose";
  if (has_chamber_) pre += ",chamber_c";
  pre += ",clamped\n";
  buf_ = std::move(pre);
}

bool CompensatedLogWriter::Add(double t_s, double temp_c, const Eigen::Vector3d& accel_raw,
                               const Eigen::Vector3d& gyro_raw, int pose, double chamber_c) {
  bool clamped = false;
  const ThermalModel& m = comp_.model();
  const bool accel_determined = m.Determined(Sensor::kAccel);
  const Eigen::Vector3d a =
      accel_determined ? comp_.Apply(Sensor::kAccel, accel_raw, temp_c, &clamped) : accel_raw;
  // The gyroscope's g-sensitivity sees the compensated specific force; with
  // the accelerometer not determined there is none, and K_g f stays in.
  const Eigen::Vector3d g =
      !m.Determined(Sensor::kGyro) ? gyro_raw
      : accel_determined           ? comp_.ApplyGyro(gyro_raw, a, temp_c)
                                   : comp_.Apply(Sensor::kGyro, gyro_raw, temp_c, &clamped);
  ++summary_.rows;
  if (clamped) ++summary_.clamped_rows;
  summary_.temp_min_c = std::min(summary_.temp_min_c, temp_c);
  summary_.temp_max_c = std::max(summary_.temp_max_c, temp_c);
  buf_ += FormatDouble(t_s);
  buf_ += ',';
  buf_ += FormatDouble(temp_c);
  for (const Eigen::Vector3d* v : {&a, &g}) {
    for (int k = 0; k < 3; ++k) {
      buf_ += ',';
      buf_ += FormatDouble((*v)[k]);
    }
  }
  if (has_pose_) {
    buf_ += ',';
    buf_ += std::to_string(pose);
  }
  if (has_chamber_) {
    buf_ += ',';
    buf_ += FormatDouble(chamber_c);
  }
  buf_ += clamped ? ",1\n" : ",0\n";
  if (buf_.size() >= (1u << 20)) Flush();
  return clamped;
}

void CompensatedLogWriter::Flush() {
  out_.Write(buf_);
  buf_.clear();
}

void CompensatedLogWriter::Commit() {
  if (summary_.rows == 0) {
    ThrowInput({source_, 0, 0}, "the log has no data rows", "pass a log with samples");
  }
  Flush();
  out_.Commit();
}

}  // namespace chambercal
