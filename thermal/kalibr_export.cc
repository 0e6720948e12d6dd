#include "thermal/kalibr_export.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text_util.h"

namespace chambercal {
namespace {

// A YAML float PyYAML (Kalibr's reader) reads as a number: it needs the
// decimal point that "%e" always writes ("1e-05" would be a string).
std::string YamlFloat(double v) {
  char buf[48];
  std::snprintf(buf, sizeof(buf), "%.6e", v);
  return buf;
}

const Plateau* NearestWithNoise(const PlateausArtifact& a, double temp_c) {
  const Plateau* best = nullptr;
  for (const Plateau& p : a.plateaus) {
    if (!p.noise || p.noise->sensor[0].tau_s.empty() || p.noise->sensor[1].tau_s.empty()) continue;
    if (!best || std::abs(p.temp_c - temp_c) < std::abs(best->temp_c - temp_c)) best = &p;
  }
  return best;
}

}  // namespace

double BiasRandomWalk(const std::vector<double>& tau_s, const std::vector<double>& adev,
                      double slope_tolerance, bool* measured) {
  const size_t n = std::min(tau_s.size(), adev.size());
  if (n == 0) throw Error(ErrorKind::kInput, "an Allan curve without points");
  std::vector<double> slope;  // slope[i]: segment from point i to i + 1
  for (size_t i = 0; i + 1 < n; ++i) {
    slope.push_back(std::log(adev[i + 1] / adev[i]) / std::log(tau_s[i + 1] / tau_s[i]));
  }
  const size_t imin = std::min_element(adev.begin(), adev.begin() + n) - adev.begin();
  double log_sum = 0;
  int used = 0;
  double bound = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < n; ++i) {
    const double k = adev[i] * std::sqrt(3 / tau_s[i]);  // K if point i were pure random walk
    bound = std::min(bound, k);
    if (i <= imin) continue;
    const double mean = i + 1 < n ? (slope[i - 1] + slope[i]) / 2 : slope[i - 1];
    if (std::abs(mean - 0.5) <= slope_tolerance) {
      log_sum += std::log(k);
      ++used;
    }
  }
  *measured = used >= 2;
  return *measured ? std::exp(log_sum / used) : bound;
}

KalibrNoise ComputeKalibrNoise(const PlateausArtifact& plateaus, const ThermalModel& model,
                               const KalibrOptions& options) {
  for (int s = 0; s < 2; ++s) {
    if (plateaus.units[s] != model.units[s]) {
      throw Error(ErrorKind::kInput,
                  std::string("the ") + SensorName(static_cast<Sensor>(s)) +
                      " of the plateaus is in '" + plateaus.units[s] + "' but the model's is in '" +
                      model.units[s] + "'",
                  "pass the model fitted to these plateaus");
    }
  }
  const Plateau* p = NearestWithNoise(plateaus, options.temp_c);
  if (!p) {
    throw Error(ErrorKind::kInput, "no plateau has an Allan analysis (noise)",
                "ingest a log whose plateaus have a static interval long enough for the curve");
  }
  if (!(plateaus.summary.rate_hz > 0)) {
    throw Error(ErrorKind::kInput, "the plateaus do not give the sample rate (summary.rate_hz)");
  }
  KalibrNoise out;
  out.plateau = p->index;
  out.temp_c = p->temp_c;
  out.update_rate_hz = plateaus.summary.rate_hz;
  const double t = std::clamp(p->temp_c, model.t_min_c, model.t_max_c);
  for (int s = 0; s < 2; ++s) {
    const AllanCurve& c = p->noise->sensor[s];
    const Eigen::Vector3d k = model.Evaluate(static_cast<Sensor>(s), t).k;
    KalibrSensorNoise& o = out.sensor[s];
    for (int ax = 0; ax < 3; ++ax) {
      bool measured = false;
      const double rw = BiasRandomWalk(c.tau_s, c.adev[ax], options.slope_tolerance, &measured);
      o.noise_density[ax] = c.white_noise_density[ax] / std::abs(k[ax]);
      o.random_walk[ax] = rw / std::abs(k[ax]);
      o.random_walk_measured[ax] = measured;
    }
  }
  return out;
}

std::string FormatKalibr(const KalibrNoise& noise, const std::string& unit_id,
                         const KalibrOptions& options) {
  std::ostringstream os;
  os << "# Kalibr IMU noise model (kalibr_calibrate_imu_camera --imu), written by chambercal\n"
     << "# unit " << OneLine(unit_id) << ", Allan analysis of plateau " << noise.plateau << " at "
     << FormatDouble(noise.temp_c) << " degC (nearest to " << FormatDouble(options.temp_c)
     << " degC)\n"
     << "# Each value is the largest of the three axes; continuous-time strengths.\n";
  const char* names[2] = {"accelerometer", "gyroscope"};
  const char* units[2][2] = {{"m/s^2/sqrt(Hz)", "m/s^3/sqrt(Hz)"},
                             {"rad/s/sqrt(Hz)", "rad/s^2/sqrt(Hz)"}};
  for (int s = 0; s < 2; ++s) {
    const KalibrSensorNoise& n = noise.sensor[s];
    const bool all_measured =
        n.random_walk_measured[0] && n.random_walk_measured[1] && n.random_walk_measured[2];
    os << "# " << names[s] << " per axis x y z: noise density " << YamlFloat(n.noise_density[0])
       << " " << YamlFloat(n.noise_density[1]) << " " << YamlFloat(n.noise_density[2])
       << ", random walk " << YamlFloat(n.random_walk[0]) << " " << YamlFloat(n.random_walk[1])
       << " " << YamlFloat(n.random_walk[2]) << "\n";
    if (!all_measured) {
      os << "# " << names[s] << "_random_walk NOT MEASURED on axes";
      for (int ax = 0; ax < 3; ++ax) {
        if (!n.random_walk_measured[ax])
          os << " "
             << "xyz"[ax];
      }
      os << ": the Allan curve ends before its +1/2-slope region; the value is the upper\n"
         << "# bound min over tau of ADEV(tau) sqrt(3/tau) (a longer static record measures it)\n";
    }
    os << names[s] << "_noise_density: " << YamlFloat(n.noise_density.maxCoeff()) << "  # "
       << units[s][0] << "\n"
       << names[s] << "_random_walk: " << YamlFloat(n.random_walk.maxCoeff()) << "  # "
       << units[s][1] << (all_measured ? "" : " (upper bound)") << "\n";
  }
  os << "update_rate: " << YamlFloat(noise.update_rate_hz) << "  # Hz\n"
     << "rostopic: " << OneLine(options.rostopic)
     << "  # placeholder: the bag's sensor_msgs/Imu topic\n";
  return os.str();
}

void WriteKalibr(const KalibrNoise& noise, const std::string& unit_id, const KalibrOptions& options,
                 const std::string& path) {
  WriteFileAtomic(path, FormatKalibr(noise, unit_id, options));
}

}  // namespace chambercal
