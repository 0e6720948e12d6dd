#include "core/profile.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/sha256.h"

namespace chambercal {
namespace {

using Json = nlohmann::json;

constexpr const char* kProfileFormat = "chambercal/profile/1";

[[noreturn]] void Bad(const std::string& path, const std::string& field, const std::string& what) {
  ThrowInput({path, 0, 0}, "sensor profile field '" + field + "' " + what,
             "see datasets/profiles/README.md for the schema");
}

double Number(const Json& o, const char* key, const std::string& where, const std::string& path,
              bool required, double fallback) {
  if (!o.contains(key)) {
    if (required) Bad(path, where + "." + key, "is missing");
    return fallback;
  }
  const Json& v = o.at(key);
  if (!v.is_number() || !std::isfinite(v.get<double>())) {
    Bad(path, where + "." + key, "must be a finite number");
  }
  return v.get<double>();
}

// A scalar (same for the three axes) or an array of three numbers.
Eigen::Vector3d Vec3(const Json& o, const char* key, const std::string& where,
                     const std::string& path, bool required, const Eigen::Vector3d& fallback) {
  if (!o.contains(key)) {
    if (required) Bad(path, where + "." + key, "is missing");
    return fallback;
  }
  const Json& v = o.at(key);
  if (v.is_number()) return Eigen::Vector3d::Constant(Number(o, key, where, path, true, 0));
  if (!v.is_array() || v.size() != 3) {
    Bad(path, where + "." + key, "must be a number or an array of three numbers");
  }
  Eigen::Vector3d out;
  for (int i = 0; i < 3; ++i) {
    if (!v[i].is_number() || !std::isfinite(v[i].get<double>())) {
      Bad(path, where + "." + key, "must hold finite numbers");
    }
    out[i] = v[i].get<double>();
  }
  return out;
}

SensorChannelProfile ParseChannel(const Json& o, const std::string& where,
                                  const std::string& path) {
  if (!o.is_object()) Bad(path, where, "must be an object");
  SensorChannelProfile c;
  if (o.contains("part")) {
    if (!o["part"].is_string()) Bad(path, where + ".part", "must be a string");
    c.part = o["part"].get<std::string>();
  }
  if (o.contains("config")) {
    if (!o["config"].is_string()) Bad(path, where + ".config", "must be a string");
    c.config = o["config"].get<std::string>();
  }
  c.sensitivity = Vec3(o, "sensitivity_counts_per_si", where, path, true, c.sensitivity);
  if ((c.sensitivity.array() <= 0).any()) {
    Bad(path, where + ".sensitivity_counts_per_si", "must be positive");
  }
  c.sensitivity_tolerance =
      Number(o, "sensitivity_tolerance", where, path, false, c.sensitivity_tolerance);
  if (o.contains("encoding")) {
    if (!o["encoding"].is_string()) Bad(path, where + ".encoding", "must be a string");
    c.encoding = o["encoding"].get<std::string>();
  }
  if (c.encoding != "signed" && c.encoding != "offset_binary") {
    Bad(path, where + ".encoding",
        "must be \"signed\" or \"offset_binary\", not '" + c.encoding + "'");
  }
  const double bits = Number(o, "bits", where, path, false, 16);
  if (bits != std::floor(bits) || bits < 2 || bits > 32) {
    Bad(path, where + ".bits", "must be an integer in [2, 32]");
  }
  c.bits = static_cast<int>(bits);
  const double half = std::ldexp(1.0, c.bits - 1);
  const double code_min = c.encoding == "signed" ? -half : 0;
  const double code_max = c.encoding == "signed" ? half - 1 : 2 * half - 1;
  c.counts_min = Number(o, "counts_min", where, path, false, code_min);
  c.counts_max = Number(o, "counts_max", where, path, false, code_max);
  if (!(c.counts_min < c.counts_max)) Bad(path, where + ".counts_min", "must be below counts_max");
  c.zero_counts = Vec3(o, "zero_counts", where, path, false,
                       Eigen::Vector3d::Constant(c.encoding == "signed" ? 0 : half));
  c.zero_offset_si = Number(o, "zero_offset_si", where, path, false, 0);
  c.full_scale_si = Number(o, "full_scale_si", where, path, true, 0);
  if (c.full_scale_si <= 0) Bad(path, where + ".full_scale_si", "must be positive");
  c.noise_density_si = Number(o, "noise_density_si_per_sqrt_hz", where, path, false, 0);
  c.nonlinearity_pct = Number(o, "nonlinearity_pct", where, path, false, 0);
  if (c.noise_density_si < 0 || c.sensitivity_tolerance < 0 || c.zero_offset_si < 0 ||
      c.nonlinearity_pct < 0) {
    Bad(path, where, "has a negative tolerance or noise density");
  }
  return c;
}

std::string Stem(const std::string& path) { return std::filesystem::path(path).stem().string(); }

}  // namespace

SensorParams SensorChannelProfile::Nominal() const {
  SensorParams p;
  p.k = sensitivity;
  p.b = zero_counts;
  return p;
}

std::string SensorProfile::Identity() const {
  return name + " (sha256 " + sha256.substr(0, 16) + ")";
}

SensorProfile ParseProfile(const std::string& text, const std::string& path) {
  Json j;
  try {
    j = Json::parse(text);
  } catch (const Json::parse_error& e) {
    ThrowInput({path, 0, 0}, std::string("sensor profile is not valid JSON: ") + e.what(),
               "fix the file; see datasets/profiles/README.md");
  }
  if (!j.is_object() || !j.contains("format") || j["format"] != kProfileFormat) {
    ThrowInput(
        {path, 0, 0},
        std::string("not a sensor profile (expected \"format\": \"") + kProfileFormat + "\")",
        "pass a file from datasets/profiles or one written to its schema");
  }
  SensorProfile p;
  p.path = path;
  p.name = Stem(path);
  p.sha256 = Sha256Hex(text);
  if (j.contains("description") && j["description"].is_string()) {
    p.description = j["description"].get<std::string>();
  }
  for (Sensor s : kSensors) {
    const char* key = SensorName(s);
    if (!j.contains(key)) Bad(path, key, "is missing");
    p.sensor[static_cast<int>(s)] = ParseChannel(j[key], key, path);
  }
  if (j.contains("temperature") && !j["temperature"].is_null()) {
    const Json& t = j["temperature"];
    if (!t.is_object()) Bad(path, "temperature", "must be an object or null");
    TemperatureConversion& c = p.temperature;
    c.available = true;
    c.offset_c = Number(t, "offset_c", "temperature", path, true, 0);
    c.raw_offset = Number(t, "raw_offset", "temperature", path, false, 0);
    c.counts_per_c = Number(t, "counts_per_c", "temperature", path, true, 1);
    if (c.counts_per_c == 0) Bad(path, "temperature.counts_per_c", "must not be 0");
    const double bits = Number(t, "bits", "temperature", path, false, 16);
    if (bits != std::floor(bits) || bits < 2 || bits > 32) {
      Bad(path, "temperature.bits", "must be an integer in [2, 32]");
    }
    c.bits = static_cast<int>(bits);
  }
  return p;
}

std::vector<std::string> ListProfiles(const std::string& profiles_dir) {
  std::vector<std::string> names;
  std::error_code ec;
  if (profiles_dir.empty() || !std::filesystem::is_directory(profiles_dir, ec)) return names;
  for (const auto& e : std::filesystem::directory_iterator(profiles_dir, ec)) {
    if (e.path().extension() == ".json") names.push_back(e.path().stem().string());
  }
  std::sort(names.begin(), names.end());
  return names;
}

SensorProfile LoadProfile(const std::string& name_or_path, const std::string& profiles_dir) {
  if (name_or_path.empty()) {
    throw Error(ErrorKind::kUsage, "empty sensor profile name", "pass a name such as mpu6050");
  }
  const bool is_path =
      name_or_path.find('/') != std::string::npos ||
      (name_or_path.size() > 5 && name_or_path.compare(name_or_path.size() - 5, 5, ".json") == 0);
  std::string path = name_or_path;
  if (!is_path) {
    path = (std::filesystem::path(profiles_dir) / (name_or_path + ".json")).string();
    std::error_code ec;
    if (profiles_dir.empty() || !std::filesystem::is_regular_file(path, ec)) {
      std::string known;
      for (const std::string& n : ListProfiles(profiles_dir))
        known += (known.empty() ? "" : ", ") + n;
      ThrowInput({},
                 "unknown sensor profile '" + name_or_path + "'" +
                     (profiles_dir.empty() ? std::string(" (no profiles folder found)")
                                           : " in " + profiles_dir),
                 known.empty() ? std::string("pass --profiles-dir or a profile file path")
                               : "known profiles: " + known);
    }
  }
  return ParseProfile(ReadFile(path), path);
}

std::string DefaultProfilesDir() {
  std::error_code ec;
  if (const char* env = std::getenv("CHAMBERCAL_PROFILES_DIR"); env != nullptr && *env != 0) {
    return env;
  }
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const auto installed = exe.parent_path().parent_path() / "share" / "chambercal" / "profiles";
    if (std::filesystem::is_directory(installed, ec)) return installed.string();
  }
  // The build compiles this file by absolute path, so __FILE__ locates the
  // source tree: <repo>/core/profile.cc -> <repo>/datasets/profiles.
  const std::filesystem::path source(__FILE__);
  if (source.is_absolute()) {
    const auto tree = source.parent_path().parent_path() / "datasets" / "profiles";
    if (std::filesystem::is_directory(tree, ec)) return tree.string();
  }
  return {};
}

}  // namespace chambercal
