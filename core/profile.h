// Sensor profiles: the nominal properties of an IMU part, read from a JSON
// data file (datasets/profiles/<name>.json, schema in the README there).
//
// A profile supplies what the pipeline must not hard-code: the output code
// range (saturation limits for ingest), the nominal sensitivity and zero
// offset (initial values and priors for fit), noise densities (expected
// Allan deviation, test tolerances) and the conversion of a raw temperature
// register to degrees Celsius.
#pragma once

#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

#include "core/sensor_model.h"

namespace chambercal {

// One sensor (accelerometer or gyroscope) of a part.
struct SensorChannelProfile {
  std::string part;    // e.g. "ADXL345"
  std::string config;  // the range/resolution setting the numbers assume
  // Nominal sensitivity per axis [counts per SI unit: counts/(m/s^2) or
  // counts/(rad/s)]: K of eq. 3 before calibration.
  Eigen::Vector3d sensitivity = Eigen::Vector3d::Ones();
  // Typical relative part-to-part spread of the sensitivity (0.05 = 5 %).
  double sensitivity_tolerance = 0.05;
  // Nominal output at zero input per axis [counts]: 0 for two's complement,
  // 2^(bits-1) for offset binary.
  Eigen::Vector3d zero_counts = Eigen::Vector3d::Zero();
  // Typical zero-input offset spread [SI unit].
  double zero_offset_si = 0;
  // Measuring range +-full_scale_si [SI unit].
  double full_scale_si = 0;
  // Output code encoding: "signed" (two's complement) or "offset_binary".
  std::string encoding = "signed";
  int bits = 16;
  // Output code limits [counts]; a sample at or beyond either limit is
  // saturated. Defaults follow from encoding and bits.
  double counts_min = -32768, counts_max = 32767;
  // White noise density [SI unit / sqrt(Hz)].
  double noise_density_si = 0;
  // Datasheet nonlinearity [% of full scale]; 0 = not stated. The report's
  // default nonlinearity limit (report/limits.h).
  double nonlinearity_pct = 0;

  // The model parameters of an ideal part: k = sensitivity, b = zero_counts,
  // alpha = 0.
  SensorParams Nominal() const;
};

// Conversion of a raw temperature register to degrees Celsius:
//   temp_c = offset_c + (raw + raw_offset) / counts_per_c
// (ITG-3200: 35 + (raw + 13200) / 280 on a signed 16-bit raw value).
struct TemperatureConversion {
  bool available = false;  // false: the part has no temperature output
  double offset_c = 0;
  double raw_offset = 0;
  double counts_per_c = 1;
  int bits = 16;  // width of the signed raw register

  double ToCelsius(double raw) const { return offset_c + (raw + raw_offset) / counts_per_c; }
};

struct SensorProfile {
  std::string name;         // file stem, e.g. "adxl345_itg3200"
  std::string description;  // one line
  std::string path;         // the file it was read from (for messages)
  // SHA-256 of the file's bytes (lower-case hex, core/sha256.h): the profile
  // by content, wherever the file lies.
  std::string sha256;
  std::array<SensorChannelProfile, 2> sensor;  // index by Sensor
  TemperatureConversion temperature;

  const SensorChannelProfile& Channel(Sensor s) const { return sensor[static_cast<int>(s)]; }
  // How reports name the profile: "<name> (sha256 <first 16 hex digits>)".
  // Never the path, which names a folder of the machine that made the report.
  std::string Identity() const;
};

// Parses a profile document (format "chambercal/profile/1"): `text` is the
// file's bytes (their SHA-256 is the profile's sha256), `path` names the file
// in error messages and gives the name. Throws chambercal::Error (kInput)
// naming the field that is missing or invalid.
SensorProfile ParseProfile(const std::string& text, const std::string& path);

// Loads a profile by name (`<profiles_dir>/<name>.json`) or by path (anything
// containing '/' or ending in ".json"). An unknown name throws kInput listing
// the profiles that exist in `profiles_dir`.
SensorProfile LoadProfile(const std::string& name_or_path, const std::string& profiles_dir);

// Names (file stems) of the profiles in a folder, sorted.
std::vector<std::string> ListProfiles(const std::string& profiles_dir);

// The folder the command line uses when none is given, first that exists of:
// $CHAMBERCAL_PROFILES_DIR; <executable dir>/../share/chambercal/profiles (an
// installed tree); the source tree's datasets/profiles (a build from the
// repository). Empty when none exists.
std::string DefaultProfilesDir();

}  // namespace chambercal
