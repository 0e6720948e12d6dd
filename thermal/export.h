// Exports of a temperature model for firmware and other tools.
//
//   kPx4       PX4 thermal compensation parameters (TC_A<n>_*, TC_G<n>_*) as a
//              QGroundControl parameter file (tab separated
//              "vehicle component name value type"). PX4 corrects
//                 corrected = (raw_si - X(T)) .* SCL,
//                 X(T) = X0 + X1 dT + X2 dT^2 + X3 dT^3,  dT = T - TREF,
//              T clamped to [TMIN, TMAX], in the sensor frame before the board
//              rotation, raw_si the driver's output in m/s^2 or rad/s
//              (PX4 TemperatureCompensation::calc_thermal_offsets_3D and
//              VehicleAcceleration / VehicleAngularVelocity: (val - offset)
//              .emult(scale)). Written: X(T) = b(T) / s_drv (the model's bias
//              in the driver's SI units; s_drv = ExportOptions::counts_per_si),
//              TREF = the model's t_ref_c, TMIN/TMAX = its range, SCL = s_drv /
//              k(TREF), TC_*_ID = the device id, TC_A_ENABLE = TC_G_ENABLE = 1.
//              (PX4 releases after 1.11 drop SCL and use CAL_*_SCALE instead.)
//   kArduPilot ArduPilot INS_TCAL<n>_* parameters ("NAME,VALUE" lines, Mission
//              Planner's format). ArduPilot corrects (AP_InertialSensor_tempcal
//              .cpp, correct_sensor):
//                 v -= P(T - 35) - P(T_cal - 35),
//                 P(t) = (c1 t + c2 t^2 + c3 t^3) * 1e-6,
//              T and T_cal clamped to [TMIN, TMAX], T_cal the temperature of
//              the firmware's own accelerometer / gyro calibration
//              (INS_ACC_CALTEMP<n> / INS_GYR_CALTEMP<n>), v in m/s^2 or rad/s
//              after the sensor rotation and before the offsets and scales.
//              Written: ACC1..3 and GYR1..3 (X, Y, Z) = 1e6 x the coefficients
//              of b(T) / s_drv re-expanded about 35 degC without the constant
//              term, TMIN/TMAX = the model's range, ENABLE = 1.
//   kHeader    A C99 header with all 24 polynomials, t_ref, the range and a
//              static inline function that applies the full model (clamp,
//              evaluate, out = T (raw - b) / k, eq. 1-4).
//   kJson      A compact JSON ("chambercal/export/1") with the coefficients,
//              t_ref, the range and the equation, without covariances.
//
// Neither firmware format can express temperature-dependent scale or
// misalignment (PX4: a constant scale; ArduPilot: offsets only), and both
// are cubic. ExportSummary reports, over the model's range on a 0.5 degC grid
// and for the inputs +-1 g (+-rate_dps) on each axis, the error between the
// full model's correction and the export's:
//   offset: the exported offset polynomial alone (cubic truncation, float),
//   drift:  also freezing K and T at the calibration temperature (what the
//           export leaves when the firmware's static calibration is exact
//           there, misalignment included),
//   firmware: the firmware's whole chain with its own static calibration
//           model exact at that temperature: PX4 the exported SCL; ArduPilot
//           a diagonal accelerometer scale (INS_ACCSCAL) and no gyro scale at
//           all; neither has misalignment.
#pragma once

#include <Eigen/Core>
#include <array>
#include <limits>
#include <string>
#include <vector>

#include "core/artifacts.h"
#include "core/gravity.h"

namespace chambercal {

enum class ExportFormat { kPx4, kArduPilot, kHeader, kJson };

// "px4" / "ardupilot" / "header" / "json".
const char* ExportFormatName(ExportFormat f);
bool ParseExportFormat(const std::string& name, ExportFormat* f);

struct ExportOptions {
  ExportFormat format = ExportFormat::kJson;
  // Firmware formats: the firmware driver's conversion from the model's
  // output units to SI per sensor [counts per m/s^2, counts per rad/s], e.g.
  // 26.105 (256 LSB/g) and 823.6 (14.375 LSB/(deg/s)). 0: 1 when the model is
  // already in SI units; a count model without it is refused (the offsets in
  // SI depend on the driver's scale).
  std::array<double, 2> counts_per_si{0, 0};
  // PX4: parameter instance (TC_A<n>, TC_G<n>), 0..2, and the device ids
  // PX4 matches against the sensor (TC_A<n>_ID, TC_G<n>_ID; 0 = unset, PX4
  // then does not apply the compensation).
  int px4_instance = 0;
  std::array<long long, 2> px4_device_id{0, 0};
  // ArduPilot: IMU instance (INS_TCAL<n>), 1..3.
  int ardupilot_instance = 1;
  // ArduPilot: the IMU's device ids as its log has them (INS_ACC<n>_ID,
  // INS_GYR<n>_ID; 0 = unknown). INS_TCAL has no id parameter, so they are
  // named in a comment line of the file.
  std::array<long long, 2> ardupilot_device_id{0, 0};
  // Temperature [degC] at which the firmware's static calibration is assumed
  // exact for the residual errors (ArduPilot's INS_*_CALTEMP). NaN: the
  // model's t_ref_c. PX4 always uses TREF (its scale is taken there).
  double cal_temp_c = std::numeric_limits<double>::quiet_NaN();
  // Residual errors: inputs +-g on each axis for the accelerometer [m/s^2]
  // and +-rate_dps on each axis for the gyroscope [deg/s]; grid step [degC].
  double gravity_mps2 = kStandardGravity;
  double rate_dps = 100;
  double step_c = 0.5;
  // kHeader: prefix of every identifier (a C identifier).
  std::string c_prefix = "chambercal";
};

// Max over the range and inputs of |export - full| per axis, SI units. With
// a gyroscope g-sensitivity (which the firmware formats cannot carry) every
// gyro input is also taken at +-g on each axis, so all three include K_g f.
struct ExportResidual {
  Eigen::Vector3d offset_si = Eigen::Vector3d::Zero();
  Eigen::Vector3d drift_si = Eigen::Vector3d::Zero();
  Eigen::Vector3d firmware_si = Eigen::Vector3d::Zero();
  double drift_worst_temp_c = 0;  // temperature of the largest drift error
};

struct ExportSummary {
  ExportFormat format = ExportFormat::kJson;
  bool has_residual = false;  // firmware formats only
  double cal_temp_c = 0;
  std::array<ExportResidual, 2> residual;  // index by Sensor
  std::vector<std::string> warnings;
  // One line per sensor for firmware formats: the residuals in mg and deg/s.
  std::string BriefReport() const;
};

// The offset polynomial a firmware format carries, per axis: coefficients of
// b(T) / counts_per_si in (T - t_ref_c), cubic (a least-squares cubic on the
// range grid when the model's bias order is higher), SI units.
std::array<std::array<double, 4>, 3> FirmwareOffsetPolynomial(const ThermalModel& model,
                                                              Sensor sensor, double counts_per_si,
                                                              double step_c);

// Re-expands a cubic in (T - from_c) about to_c: coefficients of the same
// polynomial in (T - to_c).
std::array<double, 4> ShiftCubic(const std::array<double, 4>& c, double from_c, double to_c);

// The text of the export. Throws chambercal::Error (kUsage) for missing or
// invalid options.
std::string FormatExport(const ThermalModel& model, const ExportOptions& options,
                         ExportSummary* summary);

// FormatExport written atomically to `path`.
void WriteExport(const ThermalModel& model, const ExportOptions& options, const std::string& path,
                 ExportSummary* summary);

// Several units in one PX4 parameter file: models[n] as TC_A<n>_* and
// TC_G<n>_* (n = 0..2; options[n] with its device ids, its px4_instance set
// to n), each parameter once, summaries[n] as FormatExport's. One model
// gives FormatExport's text with px4_instance 0. Throws as FormatExport,
// and kUsage for no or more than three models.
std::string FormatPx4Instances(const std::vector<ThermalModel>& models,
                               const std::vector<ExportOptions>& options,
                               std::vector<ExportSummary>* summaries);

}  // namespace chambercal
