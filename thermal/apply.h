// Compensation of a whole log with a temperature model, streaming: the
// caller reads the log row by row (app/apply_command.cc uses ingest's
// streaming LogReader) and hands every sample to CompensatedLogWriter, which
// writes a chambercal log v1 with the sensor columns calibrated by
// Compensator::Apply (SI units: m/s^2, rad/s, platform frame; the gyroscope
// by ApplyGyro, its g-sensitivity fed the sample's compensated
// accelerometer output) and a
// `clamped` column (1 where temp_c was outside the model's range and the
// model was evaluated at the nearest end of it). A sensor the model does not
// determine (ThermalModel::Determined) keeps its raw values and unit, and
// an "# uncalibrated: <sensor> (...)" line says so. The output is written
// atomically: nothing appears at the target until Commit().
#pragma once

#include <Eigen/Core>
#include <limits>
#include <map>
#include <memory>
#include <string>

#include "core/artifacts.h"
#include "core/atomic_file.h"
#include "thermal/compensator.h"

namespace chambercal {

struct ApplySummary {
  std::string output;
  long long rows = 0;
  long long clamped_rows = 0;
  double temp_min_c = std::numeric_limits<double>::infinity();
  double temp_max_c = -std::numeric_limits<double>::infinity();
  double seconds = 0;  // set by the caller
  std::string BriefReport() const;
};

class CompensatedLogWriter {
 public:
  // `metadata`: the input log's "# key: value" lines, copied except format
  // and the unit keys; when they state accel_unit / gyro_unit that differ
  // from the model's units, throws Error(kInput) naming `source`. `has_pose`
  // and `has_chamber` add the pose and chamber_c columns.
  CompensatedLogWriter(const ThermalModel& model, const std::string& out_path,
                       const std::map<std::string, std::string>& metadata,
                       const std::string& source, bool has_pose, bool has_chamber);

  // Writes one compensated row (raw outputs in the model's units); returns
  // true when temp_c was outside the model's range (clamped).
  bool Add(double t_s, double temp_c, const Eigen::Vector3d& accel_raw,
           const Eigen::Vector3d& gyro_raw, int pose = -1, double chamber_c = 0);

  // Flushes, fsyncs and renames into place. Throws kInput when no row was
  // added.
  void Commit();

  const ApplySummary& summary() const { return summary_; }

 private:
  void Flush();

  Compensator comp_;
  AtomicFile out_;
  std::string source_;
  bool has_pose_, has_chamber_;
  std::string buf_;
  ApplySummary summary_;
};

}  // namespace chambercal
