// A program built against an installed chambercal (find_package(chambercal)
// and chambercal::compensation, or pkg-config chambercal): reads a thermal
// model (the model.json of `chambercal thermal`) and compensates the raw
// samples of a text file, one per line ('#' starts a comment):
//   <accel|gyro> <temp_c> <x> <y> <z>     raw output, in the log's units
// For each it prints the calibrated value in the platform frame [m/s^2 or
// rad/s], the 1-sigma per axis that the model's own uncertainty adds, and
// "clamped" when temp_c is outside the model's validity range.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "core/artifacts.h"
#include "core/error.h"
#include "thermal/compensator.h"

namespace {

// Reads one sample line; false when it is not one.
bool ParseSample(const std::string& line, chambercal::Sensor* sensor, double* temp_c,
                 Eigen::Vector3d* raw) {
  std::istringstream in(line);
  std::string name, rest;
  in >> name >> *temp_c >> (*raw)(0) >> (*raw)(1) >> (*raw)(2);
  return in && !(in >> rest) && chambercal::ParseSensorName(name, sensor);
}

int Run(const char* model_path, const char* samples_path) {
  const chambercal::Compensator compensator(chambercal::ReadModel(model_path));
  std::ifstream samples(samples_path);
  if (!samples) {
    std::fprintf(stderr, "error: cannot read %s\n", samples_path);
    return 1;
  }
  std::string line;
  for (int line_no = 1; std::getline(samples, line); ++line_no) {
    line = line.substr(0, line.find('#'));
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    chambercal::Sensor sensor;
    double temp_c;
    Eigen::Vector3d raw;
    if (!ParseSample(line, &sensor, &temp_c, &raw)) {
      std::fprintf(stderr, "error: %s:%d: expected '<accel|gyro> <temp_c> <x> <y> <z>'\n",
                   samples_path, line_no);
      return 1;
    }
    bool clamped = false;
    const Eigen::Vector3d si = compensator.Apply(sensor, raw, temp_c, &clamped);
    const Eigen::Matrix3d cov = compensator.ApplyCovariance(sensor, raw, temp_c);
    std::printf("%s %g: %.17g %.17g %.17g sigma %.6g %.6g %.6g%s\n",
                chambercal::SensorName(sensor), temp_c, si(0), si(1), si(2),
                std::sqrt(cov(0, 0)), std::sqrt(cov(1, 1)), std::sqrt(cov(2, 2)),
                clamped ? " clamped" : "");
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: %s model.json samples.txt\n", argv[0]);
    return 2;
  }
  try {
    return Run(argv[1], argv[2]);
  } catch (const chambercal::Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
