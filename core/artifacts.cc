#include "core/artifacts.h"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/json_reader.h"
#include "core/json_writer.h"
#include "core/text_util.h"

namespace chambercal {
namespace {

using Json = nlohmann::ordered_json;

constexpr int kPlateausVersion = 1;
constexpr int kFitVersion = 1;
constexpr int kModelVersion = 1;
constexpr int kTruthVersion = 1;

std::string FormatTag(const char* kind, int version) {
  return std::string("chambercal/") + kind + "/" + std::to_string(version);
}

// ---- finite-number validation (an artifact never carries NaN or Inf)
// The JSON pointer of the first non-finite number in j ("" for j itself),
// false when every number is finite. The pointer is built on the way back
// from that number only.
bool FindNonFinite(const Json& j, std::string* pointer) {
  switch (j.type()) {
    case Json::value_t::number_float:
      return !std::isfinite(j.get_ref<const Json::number_float_t&>());
    case Json::value_t::array: {
      const auto& items = j.get_ref<const Json::array_t&>();
      for (size_t i = 0; i < items.size(); ++i) {
        if (FindNonFinite(items[i], pointer)) {
          *pointer = "/" + std::to_string(i) + *pointer;
          return true;
        }
      }
      return false;
    }
    case Json::value_t::object:
      for (const auto& [key, value] : j.get_ref<const Json::object_t&>()) {
        if (FindNonFinite(value, pointer)) {
          *pointer = "/" + key + *pointer;
          return true;
        }
      }
      return false;
    default:
      return false;
  }
}

void ThrowNonFinite(const std::string& pointer, const std::string& path) {
  throw Error(ErrorKind::kNumerical, "refusing to write a non-finite number at " + pointer,
              "the estimate is unusable; check the input data", {path, 0, 0});
}

void CheckFinite(const Json& j, const std::string& path) {
  std::string pointer;
  if (FindNonFinite(j, &pointer)) ThrowNonFinite(pointer, path);
}

// The text a JsonWriter wrote, unless it met a NaN or infinity.
std::string Finished(JsonWriter& w, const std::string& path) {
  if (w.non_finite()) ThrowNonFinite(w.non_finite_pointer(), path);
  return w.Finish();
}

Json ParseJson(const std::string& text, const std::string& path, const char* kind, int version) {
  Json j;
  try {
    j = ReadJson(text);
  } catch (const JsonSyntaxError& e) {
    ThrowInput({path, e.line(), e.column()}, "not valid JSON: " + e.message(),
               std::string("pass a chambercal/") + kind + " artifact");
  }
  if (!j.is_object() || !j.contains("format") || !j["format"].is_string()) {
    ThrowInput({path, 0, 0}, "no \"format\" field: not a chambercal artifact",
               std::string("pass the output of the stage that writes chambercal/") + kind);
  }
  const std::string format = j["format"].get<std::string>();
  const std::string prefix = std::string("chambercal/") + kind + "/";
  if (format.rfind(prefix, 0) != 0) {
    ThrowInput({path, 0, 0},
               "artifact is '" + OneLine(format) + "', this stage reads chambercal/" + kind,
               "an artifact of another stage was passed; check the command's inputs");
  }
  if (format != FormatTag(kind, version)) {
    ThrowInput({path, 0, 0},
               "unsupported version '" + OneLine(format) + "', this build reads " +
                   FormatTag(kind, version),
               "regenerate the artifact with this version of chambercal");
  }
  return j;
}

template <typename F>
auto Guard(const std::string& path, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const Json::exception& e) {
    ThrowInput({path, 0, 0}, std::string("malformed artifact: ") + e.what(),
               "regenerate it with the stage that writes it");
  }
}

// Integer fields. nlohmann's get<int>() truncates a fractional number and is
// undefined behaviour for a number beyond the range of the type (1e300 as a
// pose id); a field that is not a whole number within range is malformed.
template <typename T>
T GetInt(const Json& v, const char* key = "") {
  constexpr T kLo = std::numeric_limits<T>::min(), kHi = std::numeric_limits<T>::max();
  if (v.is_number_unsigned()) {
    const auto u = v.get<std::uint64_t>();
    if (u <= static_cast<std::uint64_t>(kHi)) return static_cast<T>(u);
  } else if (v.is_number_integer()) {
    const auto i = v.get<std::int64_t>();
    if (i >= kLo && i <= kHi) return static_cast<T>(i);
  } else if (v.is_number_float()) {
    // -kLo is 2^31 or 2^63, exact as a double; the upper test is strict.
    const double d = v.get<double>();
    if (d == std::floor(d) && d >= static_cast<double>(kLo) && d < -static_cast<double>(kLo)) {
      return static_cast<T>(d);
    }
  } else {
    return v.get<T>();  // not a number: nlohmann's type error
  }
  throw Json::other_error::create(
      501, std::string("\"") + key + "\" must be an integer in [" + std::to_string(kLo) + ", " +
               std::to_string(kHi) + "], not " + v.dump(),
      nullptr);
}

// The text of an artifact. Strings that come from a log (metadata values,
// unit ids, file names) need not be UTF-8 (a Latin-1 "# operator: M\xfcller"),
// and dump() throws on invalid UTF-8, which surfaced as an internal error;
// invalid bytes are written as U+FFFD instead.
std::string Dump(const Json& j) {
  std::string text = j.dump(1, ' ', false, Json::error_handler_t::replace);
  text += '\n';
  return text;
}

// ---- building objects
// An object built member by member, in order, from names that differ
// (literals here): Members().Add("a", 1).Add("b", x).Build(). nlohmann's
// initializer-list form compares each name with all before it and copies
// the values; fit.json's objects have up to 30 members, and that was a third
// of the fit stage's formatting.
class Members {
 public:
  template <typename V>
  Members& Add(const char* name, V&& value) {
    using Vector = std::vector<std::pair<const std::string, Json>>;
    static_cast<Vector&>(j_.get_ref<Json::object_t&>())
        .emplace_back(name, Json(std::forward<V>(value)));
    return *this;
  }
  Json Build() { return std::move(j_); }

 private:
  Json j_ = Json::object();
};

// ---- Eigen <-> JSON
Json Vec(const Eigen::VectorXd& v) {
  Json a = Json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}
Json Mat(const Eigen::MatrixXd& m) {
  Json a = Json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) a.push_back(Vec(m.row(r).transpose()));
  return a;
}
Eigen::VectorXd ToVec(const Json& a) {
  Eigen::VectorXd v(static_cast<Eigen::Index>(a.size()));
  for (size_t i = 0; i < a.size(); ++i) v[static_cast<Eigen::Index>(i)] = a.at(i).get<double>();
  return v;
}
template <int N>
Eigen::Matrix<double, N, 1> ToFixedVec(const Json& a, const std::string& path) {
  if (!a.is_array() || a.size() != N) {
    ThrowInput({path, 0, 0}, "expected an array of " + std::to_string(N) + " numbers");
  }
  return ToVec(a);
}
Eigen::MatrixXd ToMat(const Json& a) {
  const auto rows = static_cast<Eigen::Index>(a.size());
  const auto cols = rows ? static_cast<Eigen::Index>(a.at(0).size()) : 0;
  Eigen::MatrixXd m(rows, cols);
  for (Eigen::Index r = 0; r < rows; ++r) {
    const Json& row = a.at(static_cast<size_t>(r));
    if (static_cast<Eigen::Index>(row.size()) != cols) throw Json::other_error::create(501, "ragged matrix", nullptr);
    for (Eigen::Index c = 0; c < cols; ++c) m(r, c) = row.at(static_cast<size_t>(c)).get<double>();
  }
  return m;
}
template <int N>
Eigen::Matrix<double, N, N> ToFixedMat(const Json& a, const std::string& path) {
  Eigen::MatrixXd m = ToMat(a);
  if (m.rows() != N || m.cols() != N) {
    ThrowInput({path, 0, 0}, "expected a " + std::to_string(N) + "x" + std::to_string(N) + " matrix");
  }
  return m;
}

Json Params(const ParamVector& theta) {
  Json o = Json::object();
  for (int i = 0; i < kNumParams; ++i) o[ParamNames()[i]] = theta[i];
  return o;
}
ParamVector ToParams(const Json& o) {
  ParamVector theta;
  for (int i = 0; i < kNumParams; ++i) theta[i] = o.at(ParamNames()[i]).get<double>();
  return theta;
}

Json Units(const std::array<std::string, 2>& u) { return Json{{"accel", u[0]}, {"gyro", u[1]}}; }

std::array<std::string, 2> ToUnits(const Json& j) {
  return {j.at("accel").get<std::string>(), j.at("gyro").get<std::string>()};
}

PlateauDirection ToDirection(const Json& j) {
  PlateauDirection d;
  if (!ParsePlateauDirection(j.get<std::string>(), &d)) {
    throw Json::other_error::create(
        501, "\"direction\" must be \"first\", \"heating\" or \"cooling\", not " + j.dump(),
        nullptr);
  }
  return d;
}

// ---- the same, written straight to a JsonWriter (the text Dump gives for
// the documents above). The two large artifacts, plateaus.json and fit.json,
// are written this way; the model and the truth as documents.
template <typename V>
void WriteVec(JsonWriter& w, const V& v) {
  w.BeginArray();
  for (Eigen::Index i = 0; i < v.size(); ++i) w.Double(v[i]);
  w.EndArray();
}
void WriteVec(JsonWriter& w, const std::vector<double>& v) {
  w.BeginArray();
  for (const double x : v) w.Double(x);
  w.EndArray();
}
void WriteMat(JsonWriter& w, const Eigen::MatrixXd& m) {
  w.BeginArray();
  for (Eigen::Index r = 0; r < m.rows(); ++r) WriteVec(w, m.row(r));
  w.EndArray();
}
void WriteParams(JsonWriter& w, const ParamVector& theta) {
  w.BeginObject();
  for (int i = 0; i < kNumParams; ++i) w.Field(ParamNames()[i], theta[i]);
  w.EndObject();
}
void WriteUnits(JsonWriter& w, const std::array<std::string, 2>& u) {
  w.BeginObject().Field("accel", u[0]).Field("gyro", u[1]).EndObject();
}
template <typename Strings>
void WriteStrings(JsonWriter& w, const Strings& list) {
  w.BeginArray();
  for (const auto& s : list) w.String(s);
  w.EndArray();
}

PosePlan ToPlan(const Json& a, const std::string& path) {
  // The same rules as ParsePosePlan: the fit takes up and rate at face value.
  PosePlan plan;
  for (const Json& j : a) {
    Pose p;
    p.id = GetInt<int>(j.at("pose"), "pose");
    p.up = ToFixedVec<3>(j.at("up"), path);
    p.rate_dps = ToFixedVec<3>(j.at("rate_dps"), path);
    if (p.id < 0 || plan.Find(p.id) >= 0) {
      ThrowInput({path, 0, 0}, "pose_plan: pose id " + std::to_string(p.id) +
                                   (p.id < 0 ? " is negative" : " appears twice"),
                 "regenerate the artifact with `chambercal ingest`");
    }
    if (std::abs(p.up.norm() - 1.0) > 1e-3) {
      ThrowInput({path, 0, 0},
                 "pose_plan: up vector of pose " + std::to_string(p.id) + " has norm " +
                     FormatDouble(p.up.norm()) + ", expected 1",
                 "regenerate the artifact with `chambercal ingest`");
    }
    plan.poses.push_back(p);
  }
  return plan;
}

std::vector<double> ToStd(const Json& a) { return a.get<std::vector<double>>(); }
AllanCurve ToAllan(const Json& j, const std::string& path) {
  AllanCurve c;
  c.tau_s = ToStd(j.at("tau_s"));
  for (int i = 0; i < 3; ++i) c.adev[i] = ToStd(j.at("adev").at(i));
  c.white_noise_density = ToFixedVec<3>(j.at("white_noise_density"), path);
  c.bias_instability = ToFixedVec<3>(j.at("bias_instability"), path);
  return c;
}

void WritePlan(JsonWriter& w, const PosePlan& plan) {
  w.BeginArray();
  for (const Pose& p : plan.poses) {
    w.BeginObject().Field("pose", p.id);
    WriteVec(w.Key("up"), p.up);
    WriteVec(w.Key("rate_dps"), p.rate_dps);
    w.EndObject();
  }
  w.EndArray();
}
// The plan's known-angle rotations (written only when there are some).
void WritePlanRotations(JsonWriter& w, const PosePlan& plan) {
  w.BeginArray();
  for (const PlanRotation& r : plan.rotations) {
    w.BeginObject().Field("from", r.from).Field("to", r.to);
    WriteVec(w.Key("axis"), r.axis);
    w.Field("angle_deg", r.angle_deg).EndObject();
  }
  w.EndArray();
}
void ToPlanRotations(const Json& a, const std::string& path, PosePlan* plan) {
  for (const Json& j : a) {
    PlanRotation r;
    r.from = GetInt<int>(j.at("from"), "from");
    r.to = GetInt<int>(j.at("to"), "to");
    r.axis = ToFixedVec<3>(j.at("axis"), path);
    r.angle_deg = j.at("angle_deg").get<double>();
    CheckPlanRotation(*plan, r, path, 0);
    plan->rotations.push_back(r);
  }
}

void WriteAllan(JsonWriter& w, const AllanCurve& c) {
  w.BeginObject();
  WriteVec(w.Key("tau_s"), c.tau_s);
  w.Key("adev").BeginArray();
  for (const auto& axis : c.adev) WriteVec(w, axis);
  w.EndArray();
  WriteVec(w.Key("white_noise_density"), c.white_noise_density);
  WriteVec(w.Key("bias_instability"), c.bias_instability);
  w.EndObject();
}

// summary.bad_rows and bad_rows_listed, when there are any.
void WriteBadRows(JsonWriter& w, const IngestSummary& s) {
  if (!s.bad_rows.empty()) {
    w.Key("bad_rows").BeginObject();
    for (const auto& [k, v] : s.bad_rows) w.Field(k, v);
    w.EndObject();
  }
  if (s.bad_rows_listed.empty()) return;
  w.Key("bad_rows_listed").BeginArray();
  for (const BadRow& b : s.bad_rows_listed) {
    w.BeginObject()
        .Field("file", b.file)
        .Field("line", b.line)
        .Field("column", b.column)
        .Field("reason", b.reason)
        .Field("message", b.message)
        .EndObject();
  }
  w.EndArray();
}

void ReadBadRows(const Json& s, IngestSummary* out) {
  if (s.contains("bad_rows")) {
    for (auto it = s.at("bad_rows").begin(); it != s.at("bad_rows").end(); ++it) {
      out->bad_rows[it.key()] = GetInt<long long>(it.value(), "bad_rows");
    }
  }
  if (!s.contains("bad_rows_listed")) return;
  for (const Json& bj : s.at("bad_rows_listed")) {
    BadRow b;
    b.file = bj.at("file").get<std::string>();
    b.line = GetInt<long long>(bj.at("line"), "line");
    b.column = GetInt<int>(bj.at("column"), "column");
    b.reason = bj.at("reason").get<std::string>();
    b.message = bj.at("message").get<std::string>();
    out->bad_rows_listed.push_back(std::move(b));
  }
}

// The enum value named `text` in field `key` of an artifact; malformed
// when the name is unknown (`hint`: how to regenerate the artifact).
template <typename E, size_t N>
E FromName(const std::string& text, const std::array<const char*, N>& names, const char* key,
           const std::string& path,
           const char* hint = "regenerate the model with `chambercal thermal`") {
  for (size_t i = 0; i < N; ++i) {
    if (text == names[i]) return static_cast<E>(i);
  }
  std::string known;
  for (const char* n : names) {
    if (*n) known += (known.empty() ? "" : ", ") + std::string(n);
  }
  ThrowInput({path, 0, 0}, std::string("'") + key + "' is '" + text + "', not one of " + known,
             hint);
}

// summary.excluded_poses, when there are any.
void WriteExcludedPoses(JsonWriter& w, const IngestSummary& s) {
  if (s.excluded_poses.empty()) return;
  w.Key("excluded_poses").BeginArray();
  for (const ExcludedPose& e : s.excluded_poses) {
    w.BeginObject()
        .Field("reason", PoseExclusionName(e.reason))
        .Field("plateau", e.plateau)
        .Field("pose", e.pose)
        .Field("n_samples", e.n_samples)
        .Field("t_start_s", e.t_start_s)
        .Field("t_end_s", e.t_end_s);
    if (e.reason == PoseExclusion::kPoseLabel) w.Field("best_match", e.best_match);
    if (!e.clipped.empty()) {
      w.Key("clipped").BeginArray();
      for (const ClippedAxis& c : e.clipped) {
        w.BeginObject().Field("axis", c.axis).Field("value", c.value).EndObject();
      }
      w.EndArray();
    }
    w.EndObject();
  }
  w.EndArray();
}

void ReadExcludedPoses(const Json& s, const std::string& path, IngestSummary* out) {
  if (!s.contains("excluded_poses")) return;
  for (const Json& ej : s.at("excluded_poses")) {
    ExcludedPose e;
    const std::string reason = ej.at("reason").get<std::string>();
    if (!ParsePoseExclusion(reason, &e.reason)) {
      ThrowInput({path, 0, 0}, "malformed artifact: excluded pose reason '" + reason + "'",
                 "regenerate it with the stage that writes it");
    }
    e.plateau = GetInt<int>(ej.at("plateau"), "plateau");
    e.pose = GetInt<int>(ej.at("pose"), "pose");
    e.n_samples = GetInt<long long>(ej.at("n_samples"), "n_samples");
    e.t_start_s = ej.at("t_start_s").get<double>();
    e.t_end_s = ej.at("t_end_s").get<double>();
    if (ej.contains("best_match")) e.best_match = GetInt<int>(ej.at("best_match"), "best_match");
    if (ej.contains("clipped")) {
      for (const Json& cj : ej.at("clipped")) {
        e.clipped.push_back({cj.at("axis").get<std::string>(), cj.at("value").get<double>()});
      }
    }
    out->excluded_poses.push_back(std::move(e));
  }
}

}  // namespace

// ---------------------------------------------------------------- plateaus
const char* PlateauDirectionName(PlateauDirection direction) {
  switch (direction) {
    case PlateauDirection::kFirst:
      return "first";
    case PlateauDirection::kHeating:
      return "heating";
    case PlateauDirection::kCooling:
      return "cooling";
  }
  return "";
}

bool ParsePlateauDirection(std::string_view text, PlateauDirection* direction) {
  for (PlateauDirection d :
       {PlateauDirection::kFirst, PlateauDirection::kHeating, PlateauDirection::kCooling}) {
    if (text == PlateauDirectionName(d)) {
      *direction = d;
      return true;
    }
  }
  return false;
}

std::vector<PlateauDirection> PlateauDirections(const std::vector<double>& temps_c) {
  std::vector<PlateauDirection> d;
  for (size_t i = 0; i < temps_c.size(); ++i) {
    if (i == 0) {
      d.push_back(PlateauDirection::kFirst);
    } else {
      d.push_back(temps_c[i] >= temps_c[i - 1] ? PlateauDirection::kHeating
                                               : PlateauDirection::kCooling);
    }
  }
  return d;
}

const char* PoseExclusionName(PoseExclusion reason) {
  return reason == PoseExclusion::kClipped ? "clipped" : "pose_label";
}

bool ParsePoseExclusion(const std::string& name, PoseExclusion* reason) {
  for (PoseExclusion r : {PoseExclusion::kClipped, PoseExclusion::kPoseLabel}) {
    if (name == PoseExclusionName(r)) {
      *reason = r;
      return true;
    }
  }
  return false;
}

std::string ExcludedPoseText(const ExcludedPose& e) {
  char when[64];
  std::snprintf(when, sizeof(when), " (t %.1f-%.1f s)", e.t_start_s, e.t_end_s);
  std::string s = "plateau " + std::to_string(e.plateau) + " pose " + std::to_string(e.pose) + when;
  if (e.reason == PoseExclusion::kPoseLabel) {
    return s + ": pose label, " +
           (e.best_match == e.pose ? std::string("matches no plan pose")
                                   : "matches pose " + std::to_string(e.best_match));
  }
  s += ": clipped";
  for (size_t i = 0; i < e.clipped.size(); ++i) {
    s += (i ? ", " : " ") + e.clipped[i].axis + " " + FormatDouble(e.clipped[i].value);
  }
  return s;
}

std::string ExcludedPosesText(const std::vector<ExcludedPose>& excluded, size_t max_listed) {
  std::map<std::string, int> counts;
  for (const ExcludedPose& e : excluded) ++counts[PoseExclusionName(e.reason)];
  std::string by_reason, listed;
  for (const auto& [k, v] : counts) {
    by_reason += (by_reason.empty() ? "" : ", ") + k + " " + std::to_string(v);
  }
  for (size_t i = 0; i < excluded.size() && i < max_listed; ++i) {
    listed += (i ? "; " : "") + ExcludedPoseText(excluded[i]);
  }
  if (excluded.size() > max_listed && max_listed > 0) listed += "; ...";
  const std::string head = std::to_string(excluded.size()) +
                           (excluded.size() == 1 ? " pose run (" : " pose runs (") + by_reason + ")";
  return max_listed == 0 ? head : head + ": " + listed;
}

std::string BadRowsText(const std::map<std::string, long long>& counts,
                        const std::vector<BadRow>& listed) {
  long long total = 0;
  std::string by_reason, lines;
  for (const auto& [k, v] : counts) {
    total += v;
    by_reason += (by_reason.empty() ? "" : ", ") + k + " " + std::to_string(v);
  }
  for (const BadRow& b : listed) {
    lines += (lines.empty() ? "" : ", ") + b.file + ":" + std::to_string(b.line) + ":" +
             std::to_string(b.column) + " " + b.reason;
  }
  if (static_cast<long long>(listed.size()) < total) lines += ", ...";
  return std::to_string(total) + " not read (" + by_reason + "; " + lines + ")";
}

// Written straight to text, as FormatFit.
std::string FormatPlateaus(const PlateausArtifact& a) {
  JsonWriter w;
  w.BeginObject()
      .Field("format", FormatTag("plateaus", kPlateausVersion))
      .Field("unit_id", a.unit_id)
      .Field("sensor_profile", a.sensor_profile);
  w.Key("metadata").BeginObject();
  for (const auto& [k, v] : a.metadata) w.Field(k, v);
  w.EndObject();
  WriteUnits(w.Key("units"), a.units);
  w.Field("gravity_mps2", a.gravity_mps2);
  w.Key("summary").BeginObject();
  WriteStrings(w.Key("files"), a.summary.files);
  w.Field("rows_read", a.summary.rows_read).Field("rows_used", a.summary.rows_used);
  w.Key("rejected").BeginObject();
  for (const auto& [k, v] : a.summary.rejected) w.Field(k, v);
  w.EndObject().Field("duration_s", a.summary.duration_s).Field("rate_hz", a.summary.rate_hz);
  if (!a.summary.notes.empty()) WriteStrings(w.Key("notes"), a.summary.notes);
  WriteBadRows(w, a.summary);
  WriteExcludedPoses(w, a.summary);
  w.EndObject();
  WritePlan(w.Key("pose_plan"), a.plan);
  if (!a.plan.rotations.empty()) WritePlanRotations(w.Key("pose_plan_rotations"), a.plan);
  w.Key("plateaus").BeginArray();
  for (const Plateau& p : a.plateaus) {
    w.BeginObject()
        .Field("index", p.index)
        .Field("temp_c", p.temp_c)
        .Field("temp_min_c", p.temp_min_c)
        .Field("temp_max_c", p.temp_max_c)
        .Field("t_start_s", p.t_start_s)
        .Field("t_end_s", p.t_end_s)
        .Field("direction", PlateauDirectionName(p.direction));
    w.Key("poses").BeginArray();
    for (const PoseStats& st : p.poses) {
      w.BeginObject()
          .Field("pose", st.pose)
          .Field("n_samples", st.n_samples)
          .Field("t_start_s", st.t_start_s)
          .Field("t_end_s", st.t_end_s)
          .Field("temp_c", st.temp_c);
      WriteVec(w.Key("accel_mean"), st.mean[0]);
      WriteMat(w.Key("accel_cov"), st.cov[0]);
      WriteVec(w.Key("gyro_mean"), st.mean[1]);
      WriteMat(w.Key("gyro_cov"), st.cov[1]);
      if (st.bad_rows > 0) w.Field("bad_rows", st.bad_rows);
      w.EndObject();
    }
    w.EndArray();
    if (p.noise) {
      w.Key("noise")
          .BeginObject()
          .Field("t_start_s", p.noise->t_start_s)
          .Field("t_end_s", p.noise->t_end_s);
      WriteAllan(w.Key("accel"), p.noise->sensor[0]);
      WriteAllan(w.Key("gyro"), p.noise->sensor[1]);
      w.EndObject();
    }
    if (!p.temp_known) w.Field("temp_known", false);
    if (!p.motion.empty()) {
      w.Key("motion").BeginArray();
      for (const MotionSegment& m : p.motion) {
        w.BeginObject().Field("from", m.from).Field("to", m.to);
        WriteVec(w.Key("t_s"), m.t_s);
        w.Key("gyro").BeginArray();
        for (const auto& axis : m.gyro) WriteVec(w, axis);
        w.EndArray().EndObject();
      }
      w.EndArray();
    }
    w.EndObject();
  }
  w.EndArray();
  w.Key("trace").BeginObject();
  WriteVec(w.Key("t_s"), a.trace_t_s);
  WriteVec(w.Key("temp_c"), a.trace_temp_c);
  if (!a.trace_chamber_c.empty()) WriteVec(w.Key("chamber_c"), a.trace_chamber_c);
  w.EndObject();
  if (a.device_ids[0] != 0 || a.device_ids[1] != 0) {
    w.Key("device_ids")
        .BeginObject()
        .Field("accel", static_cast<long long>(a.device_ids[0]))
        .Field("gyro", static_cast<long long>(a.device_ids[1]))
        .EndObject();
  }
  if (a.imu_instance >= 0) w.Field("imu_instance", static_cast<long long>(a.imu_instance));
  w.EndObject();
  return Finished(w, "plateaus");
}

PlateausArtifact ParsePlateaus(const std::string& text, const std::string& path) {
  const Json j = ParseJson(text, path, "plateaus", kPlateausVersion);
  return Guard(path, [&] {
    PlateausArtifact a;
    a.unit_id = j.at("unit_id").get<std::string>();
    a.sensor_profile = j.at("sensor_profile").get<std::string>();
    for (auto it = j.at("metadata").begin(); it != j.at("metadata").end(); ++it) {
      a.metadata[it.key()] = it.value().get<std::string>();
    }
    a.units = ToUnits(j.at("units"));
    a.gravity_mps2 = j.at("gravity_mps2").get<double>();
    const Json& s = j.at("summary");
    a.summary.files = s.at("files").get<std::vector<std::string>>();
    a.summary.rows_read = GetInt<long long>(s.at("rows_read"), "rows_read");
    a.summary.rows_used = GetInt<long long>(s.at("rows_used"), "rows_used");
    for (auto it = s.at("rejected").begin(); it != s.at("rejected").end(); ++it) {
      a.summary.rejected[it.key()] = GetInt<long long>(it.value(), "rejected");
    }
    a.summary.duration_s = s.at("duration_s").get<double>();
    a.summary.rate_hz = s.at("rate_hz").get<double>();
    if (s.contains("notes")) a.summary.notes = s.at("notes").get<std::vector<std::string>>();
    ReadBadRows(s, &a.summary);
    ReadExcludedPoses(s, path, &a.summary);
    a.plan = ToPlan(j.at("pose_plan"), path);
    if (j.contains("pose_plan_rotations")) {
      ToPlanRotations(j.at("pose_plan_rotations"), path, &a.plan);
    }
    for (const Json& pj : j.at("plateaus")) {
      Plateau p;
      p.index = GetInt<int>(pj.at("index"), "index");
      p.temp_c = pj.at("temp_c").get<double>();
      p.temp_min_c = pj.at("temp_min_c").get<double>();
      p.temp_max_c = pj.at("temp_max_c").get<double>();
      p.t_start_s = pj.at("t_start_s").get<double>();
      p.t_end_s = pj.at("t_end_s").get<double>();
      p.direction = ToDirection(pj.at("direction"));
      for (const Json& sj : pj.at("poses")) {
        PoseStats st;
        st.pose = GetInt<int>(sj.at("pose"), "pose");
        st.n_samples = GetInt<long long>(sj.at("n_samples"), "n_samples");
        st.t_start_s = sj.at("t_start_s").get<double>();
        st.t_end_s = sj.at("t_end_s").get<double>();
        st.temp_c = sj.at("temp_c").get<double>();
        st.mean[0] = ToFixedVec<3>(sj.at("accel_mean"), path);
        st.cov[0] = ToFixedMat<3>(sj.at("accel_cov"), path);
        st.mean[1] = ToFixedVec<3>(sj.at("gyro_mean"), path);
        st.cov[1] = ToFixedMat<3>(sj.at("gyro_cov"), path);
        if (sj.contains("bad_rows")) st.bad_rows = GetInt<long long>(sj.at("bad_rows"), "bad_rows");
        p.poses.push_back(st);
      }
      if (pj.contains("noise")) {
        const Json& nj = pj.at("noise");
        NoiseStats n;
        n.t_start_s = nj.at("t_start_s").get<double>();
        n.t_end_s = nj.at("t_end_s").get<double>();
        n.sensor[0] = ToAllan(nj.at("accel"), path);
        n.sensor[1] = ToAllan(nj.at("gyro"), path);
        p.noise = n;
      }
      if (pj.contains("temp_known")) p.temp_known = pj.at("temp_known").get<bool>();
      if (pj.contains("motion")) {
        for (const Json& mj : pj.at("motion")) {
          MotionSegment m;
          m.from = GetInt<int>(mj.at("from"), "from");
          m.to = GetInt<int>(mj.at("to"), "to");
          m.t_s = ToStd(mj.at("t_s"));
          if (mj.at("gyro").size() != 3) ThrowInput({path, 0, 0}, "motion gyro must have 3 axes");
          for (int i = 0; i < 3; ++i) m.gyro[i] = ToStd(mj.at("gyro").at(i));
          if (m.gyro[0].size() != m.t_s.size() || m.gyro[1].size() != m.t_s.size() ||
              m.gyro[2].size() != m.t_s.size()) {
            ThrowInput({path, 0, 0}, "motion segment axes and t_s differ in length");
          }
          p.motion.push_back(std::move(m));
        }
      }
      a.plateaus.push_back(std::move(p));
    }
    a.trace_t_s = ToStd(j.at("trace").at("t_s"));
    a.trace_temp_c = ToStd(j.at("trace").at("temp_c"));
    if (j.at("trace").contains("chamber_c")) {
      a.trace_chamber_c = ToStd(j.at("trace").at("chamber_c"));
    }
    if (j.contains("device_ids")) {
      const char* keys[2] = {"accel", "gyro"};
      for (int s = 0; s < 2; ++s) {
        const long long id = GetInt<long long>(j.at("device_ids").at(keys[s]), "device_ids");
        if (id < 0 || id > 0xffffffffLL) {
          ThrowInput({path, 0, 0}, std::string("device_ids.") + keys[s] + " is out of range");
        }
        a.device_ids[s] = static_cast<uint32_t>(id);
      }
    }
    if (j.contains("imu_instance")) {
      const long long i = GetInt<long long>(j.at("imu_instance"), "imu_instance");
      if (i < 0 || i > 255) ThrowInput({path, 0, 0}, "imu_instance is out of range 0..255");
      a.imu_instance = static_cast<int>(i);
    }
    return a;
  });
}

// ---------------------------------------------------------------- fit
std::string ConsistencyText(const SensorFit& f) {
  auto g3 = [](double v) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%.3g", v);
    return std::string(buf);
  };
  std::string s = "chi2/dof " + g3(f.dof > 0 ? f.chi2 / f.dof : 0) + " (chi2 " + g3(f.chi2) +
                  " on " + std::to_string(f.dof) + " dof), p " + g3(f.p_value);
  if (!f.worst_poses.empty()) {
    s += "; worst poses by studentized leave-one-out t2 (3 dof):";
    for (size_t i = 0; i < f.worst_poses.size(); ++i) {
      const PoseDiscrepancy& d = f.worst_poses[i];
      s += std::string(i ? ", " : " ") + std::to_string(d.pose) + " (" +
           (d.train ? "train" : "test") + ") " + g3(d.t2);
    }
  }
  return s;
}

namespace {
constexpr std::array<const char*, 4> kLeverArmUseNames = {"none", "estimated", "excluded",
                                                          "ignored"};

void WriteLeverArm(JsonWriter& w, const LeverArmFit& l) {
  w.BeginObject().Field("use", LeverArmUseName(l.use)).Field("spinning_poses", l.spinning_poses);
  if (l.use == LeverArmUse::kEstimated) {
    WriteVec(w.Key("r_m"), l.r_m);
    WriteVec(w.Key("std_m"), Eigen::Vector3d(l.covariance.diagonal().cwiseMax(0).cwiseSqrt()));
    WriteMat(w.Key("covariance"), l.covariance);
  }
  w.EndObject();
}

LeverArmFit ToLeverArm(const Json& j, const std::string& path) {
  LeverArmFit l;
  l.use = FromName<LeverArmUse>(j.at("use").get<std::string>(), kLeverArmUseNames,
                                "lever_arm.use", path,
                                "regenerate the fit with `chambercal fit`");
  l.spinning_poses = GetInt<int>(j.at("spinning_poses"), "spinning_poses");
  if (l.use == LeverArmUse::kEstimated) {
    l.r_m = ToFixedVec<3>(j.at("r_m"), path);
    l.covariance = ToFixedMat<3>(j.at("covariance"), path);
  }
  return l;
}

// K_g's entries by name, their 1 sigma and covariance (row-major order).
void WriteGSensitivity(JsonWriter& w, const GSensitivityFit& g) {
  w.BeginObject();
  for (int i = 0; i < kNumGSensitivity; ++i) w.Field(GSensitivityNames()[i], g.k_g(i / 3, i % 3));
  w.Key("std").BeginObject();
  for (int i = 0; i < kNumGSensitivity; ++i) {
    w.Field(GSensitivityNames()[i], std::sqrt(std::max(0.0, g.covariance(i, i))));
  }
  w.EndObject();
  WriteMat(w.Key("covariance"), g.covariance);
  w.EndObject();
}

GSensitivityFit ToGSensitivity(const Json& j, const std::string& path) {
  GSensitivityFit g;
  g.use = GSensitivityUse::kEstimated;
  for (int i = 0; i < kNumGSensitivity; ++i) {
    g.k_g(i / 3, i % 3) = j.at(GSensitivityNames()[i]).get<double>();
  }
  g.covariance = ToFixedMat<kNumGSensitivity>(j.at("covariance"), path);
  return g;
}

void WriteNonlinearity(JsonWriter& w, const NonlinearityFit& n) {
  w.BeginObject().Field("p_threshold", n.p_threshold);
  w.Key("axes").BeginArray();
  for (const AxisNonlinearity& a : n.axis) {
    w.BeginObject()
        .Field("quadratic", a.quadratic)
        .Field("quadratic_std", a.quadratic_std)
        .Field("range", a.range)
        .Field("pct", a.pct)
        .Field("pct_std", a.pct_std)
        .Field("z", a.z)
        .Field("p_value", a.p_value)
        .Field("significant", a.significant)
        .EndObject();
  }
  w.EndArray();
  WriteMat(w.Key("covariance"), n.covariance);
  w.EndObject();
}

NonlinearityFit ToNonlinearity(const Json& j, const std::string& path) {
  NonlinearityFit n;
  n.p_threshold = j.at("p_threshold").get<double>();
  const Json& axes = j.at("axes");
  if (!axes.is_array() || axes.size() != 3) {
    ThrowInput({path, 0, 0}, "nonlinearity.axes must hold 3 axes",
               "regenerate the fit with `chambercal fit`");
  }
  for (size_t i = 0; i < 3; ++i) {
    const Json& aj = axes.at(i);
    AxisNonlinearity& a = n.axis[i];
    a.quadratic = aj.at("quadratic").get<double>();
    a.quadratic_std = aj.at("quadratic_std").get<double>();
    a.range = aj.at("range").get<double>();
    a.pct = aj.at("pct").get<double>();
    a.pct_std = aj.at("pct_std").get<double>();
    a.z = aj.at("z").get<double>();
    a.p_value = aj.at("p_value").get<double>();
    a.significant = aj.at("significant").get<bool>();
  }
  n.covariance = ToFixedMat<3>(j.at("covariance"), path);
  return n;
}

void WriteSensorFit(JsonWriter& w, const SensorFit& f) {
  const Eigen::VectorXd sd = f.covariance.diagonal().cwiseMax(0).cwiseSqrt();
  const Eigen::VectorXd crb_sd = f.crb.diagonal().cwiseMax(0).cwiseSqrt();
  w.BeginObject()
      .Field("status", f.status)
      .Field("converged", f.converged)
      .Field("iterations", f.iterations)
      .Field("cost", f.cost);
  WriteParams(w.Key("params"), f.params);
  WriteParams(w.Key("std"), sd);
  WriteParams(w.Key("crb_std"), crb_sd);
  WriteMat(w.Key("covariance"), f.covariance);
  WriteMat(w.Key("crb"), f.crb);
  w.Field("rms_train_si", f.rms_train_si)
      .Field("rms_test_si", f.rms_test_si)
      .Field("rms_raw_train_si", f.rms_raw_train_si)
      .Field("rms_raw_test_si", f.rms_raw_test_si);
  w.Key("residuals").BeginArray();
  for (const PoseResidual& r : f.residuals) {
    w.BeginObject()
        .Field("pose", r.pose)
        .Field("split", r.train ? "train" : "test")
        .Field("outlier", r.outlier);
    WriteVec(w.Key("residual_si"), r.residual_si);
    WriteVec(w.Key("raw_residual_si"), r.raw_residual_si);
    w.Field("kind", r.kind).Field("unit", r.unit);
    WriteVec(w.Key("residual"), r.residual);
    WriteVec(w.Key("raw_residual"), r.raw_residual);
    w.Field("rho", r.rho).Field("weight", r.weight).EndObject();
  }
  w.EndArray().Field("gauge", f.gauge);
  WriteStrings(w.Key("fixed_params"), f.fixed_params);
  WriteMat(w.Key("correlation"), f.correlation);
  WriteParams(w.Key("std_over_crb"), f.std_over_crb);
  w.Field("crb_noise", f.crb_noise)
      .Field("residual_unit", f.residual_unit)
      .Field("rms_train", f.rms_train)
      .Field("rms_test", f.rms_test)
      .Field("rms_raw_train", f.rms_raw_train)
      .Field("rms_raw_test", f.rms_raw_test)
      .Field("dof", f.dof)
      .Field("robust_loss", f.robust_loss)
      .Field("robust_scale_sigma", f.robust_scale_sigma)
      .Field("robust_iterations", f.robust_iterations);
  w.Key("outliers").BeginArray();
  for (const int i : f.outliers) w.Int(i);
  w.EndArray().Field("residual_scale", f.residual_scale);
  if (f.p_value >= 0) {
    w.Field("chi2", f.chi2).Field("p_value", f.p_value);
    w.Key("worst_poses").BeginArray();
    for (const PoseDiscrepancy& d : f.worst_poses) {
      w.BeginObject()
          .Field("pose", d.pose)
          .Field("split", d.train ? "train" : "test")
          .Field("t2", d.t2)
          .Field("p_value", d.p_value)
          .EndObject();
    }
    w.EndArray();
  }
  if (f.rms_cv_si >= 0) {
    w.Field("rms_cv_si", f.rms_cv_si)
        .Field("rms_cv_expected_si", f.rms_cv_expected_si)
        .Field("rms_cv", f.rms_cv)
        .Field("rms_cv_expected", f.rms_cv_expected);
  }
  if (f.lever_arm.use != LeverArmUse::kNone) WriteLeverArm(w.Key("lever_arm"), f.lever_arm);
  if (f.g_sensitivity.use == GSensitivityUse::kEstimated) {
    WriteGSensitivity(w.Key("g_sensitivity"), f.g_sensitivity);
  }
  if (!f.reason.empty()) w.Field("reason", f.reason);
  if (f.nonlinearity) WriteNonlinearity(w.Key("nonlinearity"), *f.nonlinearity);
  w.EndObject();
}
SensorFit ToSensorFit(const Json& j, const std::string& path) {
  SensorFit f;
  f.status = j.at("status").get<std::string>();
  f.converged = j.at("converged").get<bool>();
  f.iterations = GetInt<int>(j.at("iterations"), "iterations");
  f.cost = j.at("cost").get<double>();
  f.params = ToParams(j.at("params"));
  f.covariance = ToFixedMat<kNumParams>(j.at("covariance"), path);
  f.crb = ToFixedMat<kNumParams>(j.at("crb"), path);
  f.rms_train_si = j.at("rms_train_si").get<double>();
  f.rms_test_si = j.at("rms_test_si").get<double>();
  f.rms_raw_train_si = j.at("rms_raw_train_si").get<double>();
  f.rms_raw_test_si = j.at("rms_raw_test_si").get<double>();
  for (const Json& rj : j.at("residuals")) {
    PoseResidual r;
    r.pose = GetInt<int>(rj.at("pose"), "pose");
    r.train = rj.at("split").get<std::string>() == "train";
    r.outlier = rj.at("outlier").get<bool>();
    r.residual_si = ToFixedVec<3>(rj.at("residual_si"), path);
    r.raw_residual_si = ToFixedVec<3>(rj.at("raw_residual_si"), path);
    // Appended keys are optional (artifacts written before they existed).
    if (rj.contains("kind")) r.kind = rj.at("kind").get<std::string>();
    if (rj.contains("unit")) r.unit = rj.at("unit").get<std::string>();
    if (rj.contains("residual")) r.residual = ToFixedVec<3>(rj.at("residual"), path);
    if (rj.contains("raw_residual")) r.raw_residual = ToFixedVec<3>(rj.at("raw_residual"), path);
    if (rj.contains("rho")) r.rho = rj.at("rho").get<double>();
    if (rj.contains("weight")) r.weight = rj.at("weight").get<double>();
    f.residuals.push_back(r);
  }
  if (j.contains("gauge")) f.gauge = j.at("gauge").get<std::string>();
  if (j.contains("fixed_params")) {
    f.fixed_params = j.at("fixed_params").get<std::vector<std::string>>();
  }
  if (j.contains("correlation")) f.correlation = ToFixedMat<kNumParams>(j.at("correlation"), path);
  if (j.contains("std_over_crb")) f.std_over_crb = ToParams(j.at("std_over_crb"));
  if (j.contains("crb_noise")) f.crb_noise = j.at("crb_noise").get<std::string>();
  if (j.contains("residual_unit")) f.residual_unit = j.at("residual_unit").get<std::string>();
  if (j.contains("rms_train")) f.rms_train = j.at("rms_train").get<double>();
  if (j.contains("rms_test")) f.rms_test = j.at("rms_test").get<double>();
  if (j.contains("rms_raw_train")) f.rms_raw_train = j.at("rms_raw_train").get<double>();
  if (j.contains("rms_raw_test")) f.rms_raw_test = j.at("rms_raw_test").get<double>();
  if (j.contains("dof")) f.dof = GetInt<int>(j.at("dof"), "dof");
  if (j.contains("robust_loss")) f.robust_loss = j.at("robust_loss").get<std::string>();
  if (j.contains("robust_scale_sigma")) {
    f.robust_scale_sigma = j.at("robust_scale_sigma").get<double>();
  }
  if (j.contains("robust_iterations")) {
    f.robust_iterations = GetInt<int>(j.at("robust_iterations"), "robust_iterations");
  }
  if (j.contains("outliers")) f.outliers = j.at("outliers").get<std::vector<int>>();
  if (j.contains("residual_scale")) f.residual_scale = j.at("residual_scale").get<double>();
  if (j.contains("p_value")) {
    f.chi2 = j.at("chi2").get<double>();
    f.p_value = j.at("p_value").get<double>();
    for (const Json& dj : j.at("worst_poses")) {
      PoseDiscrepancy d;
      d.pose = GetInt<int>(dj.at("pose"), "pose");
      d.train = dj.at("split").get<std::string>() == "train";
      d.t2 = dj.at("t2").get<double>();
      d.p_value = dj.at("p_value").get<double>();
      f.worst_poses.push_back(d);
    }
  }
  if (j.contains("rms_cv_si")) {
    f.rms_cv_si = j.at("rms_cv_si").get<double>();
    f.rms_cv_expected_si = j.at("rms_cv_expected_si").get<double>();
    f.rms_cv = j.at("rms_cv").get<double>();
    f.rms_cv_expected = j.at("rms_cv_expected").get<double>();
  }
  if (j.contains("lever_arm")) f.lever_arm = ToLeverArm(j.at("lever_arm"), path);
  if (j.contains("g_sensitivity")) f.g_sensitivity = ToGSensitivity(j.at("g_sensitivity"), path);
  if (j.contains("reason")) f.reason = j.at("reason").get<std::string>();
  if (j.contains("nonlinearity")) f.nonlinearity = ToNonlinearity(j.at("nonlinearity"), path);
  return f;
}
}  // namespace

// Written straight to text (JsonWriter): fit.json is the largest artifact,
// and building it as a document first would cost more than the rest of its
// formatting.
std::string FormatFit(const FitArtifact& a) {
  JsonWriter w;
  w.BeginObject()
      .Field("format", FormatTag("fit", kFitVersion))
      .Field("unit_id", a.unit_id)
      .Field("mode", a.mode);
  WriteUnits(w.Key("units"), a.units);
  w.Field("gravity_mps2", a.gravity_mps2);
  WriteStrings(w.Key("param_order"), ParamNames());
  w.Key("plateaus").BeginArray();
  for (const PlateauFit& p : a.plateaus) {
    w.BeginObject()
        .Field("plateau", p.plateau)
        .Field("temp_c", p.temp_c)
        .Field("direction", PlateauDirectionName(p.direction));
    WriteSensorFit(w.Key("accel"), p.sensor[0]);
    WriteSensorFit(w.Key("gyro"), p.sensor[1]);
    w.EndObject();
  }
  w.EndArray().EndObject();
  return Finished(w, "fit");
}

FitArtifact ParseFit(const std::string& text, const std::string& path) {
  const Json j = ParseJson(text, path, "fit", kFitVersion);
  return Guard(path, [&] {
    FitArtifact a;
    a.unit_id = j.at("unit_id").get<std::string>();
    a.mode = j.at("mode").get<std::string>();
    a.units = ToUnits(j.at("units"));
    a.gravity_mps2 = j.at("gravity_mps2").get<double>();
    for (const Json& pj : j.at("plateaus")) {
      PlateauFit p;
      p.plateau = GetInt<int>(pj.at("plateau"), "plateau");
      p.temp_c = pj.at("temp_c").get<double>();
      p.direction = ToDirection(pj.at("direction"));
      p.sensor[0] = ToSensorFit(pj.at("accel"), path);
      p.sensor[1] = ToSensorFit(pj.at("gyro"), path);
      a.plateaus.push_back(std::move(p));
    }
    return a;
  });
}

// ---------------------------------------------------------------- model
double ParamPolynomial::Evaluate(double dt) const {
  double v = 0;
  for (size_t i = coeffs.size(); i-- > 0;) v = v * dt + coeffs[i];
  return v;
}

double ParamPolynomial::StdDev(double dt) const {
  const auto n = static_cast<Eigen::Index>(coeffs.size());
  if (covariance.rows() != n || n == 0) return 0;
  Eigen::VectorXd basis(n);
  double p = 1;
  for (Eigen::Index i = 0; i < n; ++i, p *= dt) basis[i] = p;
  return std::sqrt(std::max(0.0, basis.dot(covariance * basis)));
}

SensorParams ThermalModel::Evaluate(Sensor sensor, double temp_c) const {
  ParamVector theta;
  for (int i = 0; i < kNumParams; ++i) {
    theta[i] = params[static_cast<int>(sensor)][i].Evaluate(temp_c - t_ref_c);
  }
  return SensorParams::FromVector(theta);
}

int ThermalModel::CoeffIndex(Sensor sensor, int param, int power) const {
  int index = 0;
  for (int i = 0; i < param; ++i) {
    index += static_cast<int>(params[static_cast<int>(sensor)][i].coeffs.size());
  }
  return index + power;
}

int ThermalModel::NumCoeffs(Sensor sensor) const { return CoeffIndex(sensor, kNumParams, 0); }

namespace {

Json HysteresisJson(const HysteresisReport& h) {
  Json j{{"heating_plateaus", h.heating_plateaus},
         {"cooling_plateaus", h.cooling_plateaus},
         {"overlap_temp_c", Json::array({h.overlap_min_c, h.overlap_max_c})},
         {"z_threshold", h.z_threshold},
         {"significant_params", h.significant_params}};
  for (Sensor s : kSensors) {
    Json sj = Json::object();
    for (int i = 0; i < kNumParams; ++i) {
      const ParamHysteresis& p = h.params[static_cast<int>(s)][i];
      Json points = Json::array();
      for (const HysteresisPoint& q : p.points) {
        points.push_back(Json{{"temp_c", q.temp_c},
                              {"difference", q.difference},
                              {"std_dev", q.std_dev},
                              {"z", q.z}});
      }
      sj[ParamNames()[i]] = Json{{"max_abs_z", p.max_abs_z},
                                 {"significant", p.significant},
                                 {"points", std::move(points)}};
    }
    j[SensorName(s)] = std::move(sj);
  }
  return j;
}

HysteresisReport ToHysteresis(const Json& j) {
  HysteresisReport h;
  h.heating_plateaus = j.at("heating_plateaus").get<std::vector<int>>();
  h.cooling_plateaus = j.at("cooling_plateaus").get<std::vector<int>>();
  h.overlap_min_c = j.at("overlap_temp_c").at(0).get<double>();
  h.overlap_max_c = j.at("overlap_temp_c").at(1).get<double>();
  h.z_threshold = j.at("z_threshold").get<double>();
  h.significant_params = GetInt<int>(j.at("significant_params"), "significant_params");
  for (Sensor s : kSensors) {
    for (int i = 0; i < kNumParams; ++i) {
      const Json& pj = j.at(SensorName(s)).at(ParamNames()[i]);
      ParamHysteresis& p = h.params[static_cast<int>(s)][i];
      p.max_abs_z = pj.at("max_abs_z").get<double>();
      p.significant = pj.at("significant").get<bool>();
      for (const Json& qj : pj.at("points")) {
        p.points.push_back(HysteresisPoint{qj.at("temp_c").get<double>(),
                                           qj.at("difference").get<double>(),
                                           qj.at("std_dev").get<double>(), qj.at("z").get<double>()});
      }
    }
  }
  return h;
}

constexpr std::array<const char*, 4> kModelMethodNames = {"two_stage", "joint", "constant",
                                                          "offsets"};
constexpr std::array<const char*, 4> kParamScopeNames = {"calibrated", "drift", "base_model",
                                                         "nominal"};
constexpr std::array<const char*, 3> kModelBranchNames = {"pooled", "heating", "cooling"};
constexpr std::array<const char*, 2> kJointModeNames = {"known_orientation", "reference_free"};
constexpr std::array<const char*, 6> kJointOrderRuleNames = {
    "", "start", "empirical_bayes", "joint_aic", "joint_aic_average", "score_growth"};

Json JointJson(const JointReport& r) {
  Json j{{"mode", JointModeName(r.mode)},
         {"gauge_fixed", r.gauge_fixed},
         {"plateaus", r.plateaus},
         {"poses", r.poses}};
  for (Sensor s : kSensors) {
    const JointSensorReport& q = r.sensor[static_cast<int>(s)];
    j[SensorName(s)] = Json{{"status", q.status},
                            {"converged", q.converged},
                            {"iterations", q.iterations},
                            {"initial_chi2", q.initial_chi2},
                            {"chi2", q.chi2},
                            {"residuals", q.residuals},
                            {"coefficients", q.coefficients},
                            {"nuisance", q.nuisance},
                            {"dof", q.dof},
                            {"covariance_scale", q.covariance_scale}};
    if (q.selection != JointOrderRule::kUnrecorded) {
      j[SensorName(s)]["selection"] = JointOrderRuleName(q.selection);
    }
  }
  return j;
}

JointReport ToJoint(const Json& j, const std::string& path) {
  JointReport r;
  r.mode = FromName<JointMode>(j.at("mode").get<std::string>(), kJointModeNames, "joint.mode",
                               path);
  r.gauge_fixed = j.at("gauge_fixed").get<std::vector<std::string>>();
  r.plateaus = GetInt<int>(j.at("plateaus"), "plateaus");
  r.poses = GetInt<int>(j.at("poses"), "poses");
  for (Sensor s : kSensors) {
    const Json& q = j.at(SensorName(s));
    JointSensorReport& o = r.sensor[static_cast<int>(s)];
    o.status = q.at("status").get<std::string>();
    o.converged = q.at("converged").get<bool>();
    o.iterations = GetInt<int>(q.at("iterations"), "iterations");
    o.initial_chi2 = q.at("initial_chi2").get<double>();
    o.chi2 = q.at("chi2").get<double>();
    o.residuals = GetInt<int>(q.at("residuals"), "residuals");
    o.coefficients = GetInt<int>(q.at("coefficients"), "coefficients");
    o.nuisance = GetInt<int>(q.at("nuisance"), "nuisance");
    o.dof = GetInt<int>(q.at("dof"), "dof");
    o.covariance_scale = q.at("covariance_scale").get<double>();
    // "selection" is absent in older models.
    o.selection = FromName<JointOrderRule>(q.value("selection", std::string()),
                                           kJointOrderRuleNames, "selection", path);
  }
  return r;
}

// A sensor's {"status": "not_determined", "reason": ...} in model.json.
void ReadNotDetermined(const Json& sj, const std::string& sensor, const std::string& path,
                       std::string* reason) {
  if (sj.at("status").get<std::string>() != kStatusNotDetermined) {
    ThrowInput({path, 0, 0},
               sensor + ".status is '" + sj.at("status").get<std::string>() +
                   "'; a model sensor is either parameters or \"" + kStatusNotDetermined + "\"",
               "regenerate the model with `chambercal thermal`");
  }
  *reason = sj.at("reason").get<std::string>();
  if (reason->empty()) *reason = "not determined";
}

}  // namespace

void RequireDeterminedSensors(const ThermalModel& model, const std::string& path,
                              const std::string& what) {
  for (Sensor s : kSensors) {
    if (model.Determined(s)) continue;
    ThrowInput({path, 0, 0},
               std::string("the model's ") + SensorName(s) + " is not determined (" +
                   model.not_determined_reason[static_cast<int>(s)] + "), and " + what +
                   " needs both sensors' calibration",
               "calibrate the sensor with a sweep whose poses determine it (see the fit "
               "summary), or use `chambercal apply`, which passes its raw values through");
  }
}

const char* LeverArmUseName(LeverArmUse use) {
  return kLeverArmUseNames[static_cast<size_t>(use)];
}

std::string LeverArmText(const Eigen::Vector3d& r_m, const Eigen::Matrix3d& covariance) {
  const Eigen::Vector3d r = 1e3 * r_m;
  const Eigen::Vector3d sd = 1e3 * covariance.diagonal().cwiseMax(0).cwiseSqrt();
  char buf[160];
  std::snprintf(buf, sizeof(buf), "lever arm r = (%.2f, %.2f, %.2f) mm, sigma (%.2f, %.2f, %.2f)",
                r.x(), r.y(), r.z(), sd.x(), sd.y(), sd.z());
  return buf;
}

const std::array<const char*, kNumGSensitivity>& GSensitivityNames() {
  static constexpr std::array<const char*, kNumGSensitivity> kNames = {
      "g_xx", "g_xy", "g_xz", "g_yx", "g_yy", "g_yz", "g_zx", "g_zy", "g_zz"};
  return kNames;
}

namespace {
// (deg/s)/g per (rad/s)/(m/s^2).
constexpr double kDpsPerGPerSi = 57.295779513082320876798 * 9.80665;
}  // namespace

Eigen::Matrix3d GSensitivityDpsPerG(const Eigen::Matrix3d& k_g, const SensorParams& gyro) {
  return kDpsPerGPerSi * gyro.M().inverse() * k_g;
}

GSensitivityMatrix GSensitivityCovDpsPerG(const GSensitivityMatrix& covariance,
                                          const SensorParams& gyro) {
  const Eigen::Matrix3d a = kDpsPerGPerSi * gyro.M().inverse();
  GSensitivityMatrix j = GSensitivityMatrix::Zero();  // kron(a, I3): row-major vec(a X)
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) j.block<3, 3>(3 * r, 3 * c) = a(r, c) * Eigen::Matrix3d::Identity();
  }
  return j * covariance * j.transpose();
}

int LargestGSensitivityEntry(const Eigen::Matrix3d& g) {
  int worst = 0;
  for (int i = 1; i < kNumGSensitivity; ++i) {
    if (std::abs(g(i / 3, i % 3)) > std::abs(g(worst / 3, worst % 3))) worst = i;
  }
  return worst;
}

std::string GSensitivityText(const Eigen::Matrix3d& k_g, const GSensitivityMatrix& covariance,
                             const SensorParams& gyro) {
  const Eigen::Matrix3d g = GSensitivityDpsPerG(k_g, gyro);
  const GSensitivityMatrix cov = GSensitivityCovDpsPerG(covariance, gyro);
  const int worst = LargestGSensitivityEntry(g);
  char buf[200];
  std::snprintf(buf, sizeof(buf),
                "g-sensitivity max |K_g| %.3g deg/s/g (%s, sigma %.2g), diagonal (%.3g, %.3g, "
                "%.3g)",
                std::abs(g(worst / 3, worst % 3)), GSensitivityNames()[worst],
                std::sqrt(std::max(0.0, cov(worst, worst))), g(0, 0), g(1, 1), g(2, 2));
  return buf;
}

const char* ModelMethodName(ModelMethod m) { return kModelMethodNames[static_cast<size_t>(m)]; }
const char* ParamScopeName(ParamScope s) { return kParamScopeNames[static_cast<size_t>(s)]; }
const char* ModelBranchName(ModelBranch b) { return kModelBranchNames[static_cast<size_t>(b)]; }
const char* JointModeName(JointMode m) { return kJointModeNames[static_cast<size_t>(m)]; }
const char* JointOrderRuleName(JointOrderRule r) {
  return kJointOrderRuleNames[static_cast<size_t>(r)];
}

namespace {
Json PolynomialJson(const ParamPolynomial& p) {
  return Members()
      .Add("order", p.order)
      .Add("coeffs", p.coeffs)
      .Add("covariance", Mat(p.covariance))
      .Add("loo_rms", p.loo_rms)
      .Add("chi2", p.chi2)
      .Add("dof", p.dof)
      .Build();
}

// One polynomial of model.json (`name` for the error message).
ParamPolynomial ToPolynomial(const Json& pj, const std::string& path, const std::string& name) {
  ParamPolynomial p;
  p.order = GetInt<int>(pj.at("order"), "order");
  p.coeffs = pj.at("coeffs").get<std::vector<double>>();
  p.covariance = ToMat(pj.at("covariance"));
  p.loo_rms = pj.at("loo_rms").get<double>();
  p.chi2 = pj.at("chi2").get<double>();
  p.dof = GetInt<int>(pj.at("dof"), "dof");
  if (p.order < 0 || static_cast<int>(p.coeffs.size()) != p.order + 1 ||
      p.covariance.rows() != p.order + 1 || p.covariance.cols() != p.order + 1) {
    ThrowInput({path, 0, 0}, "parameter " + name + ": order, coefficients and covariance disagree",
               "regenerate the model with `chambercal thermal`");
  }
  return p;
}
}  // namespace

Eigen::Matrix3d ThermalModel::GSensitivityAt(double temp_c) const {
  Eigen::Matrix3d k_g = Eigen::Matrix3d::Zero();
  if (!g_sensitivity) return k_g;
  for (int i = 0; i < kNumGSensitivity; ++i) {
    k_g(i / 3, i % 3) = (*g_sensitivity)[i].Evaluate(temp_c - t_ref_c);
  }
  return k_g;
}

std::string FormatModel(const ThermalModel& a) {
  Json j;
  j["format"] = FormatTag("model", kModelVersion);
  j["unit_id"] = a.unit_id;
  j["units"] = Units(a.units);
  j["t_ref_c"] = a.t_ref_c;
  j["valid_temp_c"] = Json::array({a.t_min_c, a.t_max_c});
  j["order_criterion"] = a.criterion;
  for (Sensor s : kSensors) {
    Json sj = Json::object();
    if (!a.Determined(s)) {
      j[SensorName(s)] = Json{{"status", kStatusNotDetermined},
                              {"reason", a.not_determined_reason[static_cast<int>(s)]}};
      continue;
    }
    for (int i = 0; i < kNumParams; ++i) {
      const ParamPolynomial& p = a.params[static_cast<int>(s)][i];
      sj[ParamNames()[i]] = PolynomialJson(p);
    }
    j[SensorName(s)] = std::move(sj);
  }
  // Appended fields.
  j["method"] = ModelMethodName(a.method);
  j["branch"] = ModelBranchName(a.branch);
  j["coeff_covariance"] = Json{{"accel", Mat(a.coeff_covariance[0])},
                               {"gyro", Mat(a.coeff_covariance[1])}};
  if (a.hysteresis) j["hysteresis"] = HysteresisJson(*a.hysteresis);
  if (a.joint) j["joint"] = JointJson(*a.joint);
  if (a.lever_arm) {
    const SweepLeverArm& l = *a.lever_arm;
    j["lever_arm"] = Members()
                         .Add("r_m", Vec(l.r_m))
                         .Add("std_m", Vec(l.covariance.diagonal().cwiseMax(0).cwiseSqrt()))
                         .Add("covariance", Mat(l.covariance))
                         .Add("plateaus", l.plateaus)
                         .Add("chi2", l.chi2)
                         .Add("dof", l.dof)
                         .Build();
  }
  if (a.scope) {
    Json sj = Json::object();
    for (Sensor s : kSensors) {
      Json pj = Json::object();
      for (int i = 0; i < kNumParams; ++i) {
        pj[ParamNames()[i]] = ParamScopeName((*a.scope)[static_cast<int>(s)][i]);
      }
      sj[SensorName(s)] = std::move(pj);
    }
    j["scope"] = std::move(sj);
  }
  if (a.g_sensitivity) {
    Json gj = Json::object();
    for (int i = 0; i < kNumGSensitivity; ++i) {
      const ParamPolynomial& p = (*a.g_sensitivity)[i];
      gj[GSensitivityNames()[i]] = PolynomialJson(p);
    }
    j["g_sensitivity"] = std::move(gj);
  }
  CheckFinite(j, "model");
  return Dump(j);
}

ThermalModel ParseModel(const std::string& text, const std::string& path) {
  const Json j = ParseJson(text, path, "model", kModelVersion);
  return Guard(path, [&] {
    ThermalModel a;
    a.unit_id = j.at("unit_id").get<std::string>();
    a.units = ToUnits(j.at("units"));
    a.t_ref_c = j.at("t_ref_c").get<double>();
    a.t_min_c = j.at("valid_temp_c").at(0).get<double>();
    a.t_max_c = j.at("valid_temp_c").at(1).get<double>();
    a.criterion = j.at("order_criterion").get<std::string>();
    for (Sensor s : kSensors) {
      const Json& sj = j.at(SensorName(s));
      if (sj.contains("status")) {
        ReadNotDetermined(sj, SensorName(s), path, &a.not_determined_reason[static_cast<int>(s)]);
        continue;
      }
      for (int i = 0; i < kNumParams; ++i) {
        a.params[static_cast<int>(s)][i] = ToPolynomial(
            sj.at(ParamNames()[i]), path, std::string(SensorName(s)) + "." + ParamNames()[i]);
      }
    }
    // Appended fields (absent in older model artifacts).
    if (j.contains("method")) {
      a.method = FromName<ModelMethod>(j.at("method").get<std::string>(), kModelMethodNames,
                                       "method", path);
    }
    if (j.contains("branch")) {
      a.branch = FromName<ModelBranch>(j.at("branch").get<std::string>(), kModelBranchNames,
                                       "branch", path);
    }
    if (j.contains("coeff_covariance")) {
      for (Sensor s : kSensors) {
        const Json& cj = j.at("coeff_covariance").at(SensorName(s));
        Eigen::MatrixXd c = cj.empty() ? Eigen::MatrixXd() : ToMat(cj);
        if (c.size() != 0 && (c.rows() != a.NumCoeffs(s) || c.cols() != a.NumCoeffs(s))) {
          ThrowInput({path, 0, 0},
                     std::string("coeff_covariance.") + SensorName(s) +
                         " does not match the polynomial orders",
                     "regenerate the model with `chambercal thermal`");
        }
        a.coeff_covariance[static_cast<int>(s)] = std::move(c);
      }
    }
    if (j.contains("hysteresis")) a.hysteresis = ToHysteresis(j.at("hysteresis"));
    if (j.contains("joint")) a.joint = ToJoint(j.at("joint"), path);
    if (j.contains("lever_arm")) {
      const Json& lj = j.at("lever_arm");
      SweepLeverArm l;
      l.r_m = ToFixedVec<3>(lj.at("r_m"), path);
      l.covariance = ToFixedMat<3>(lj.at("covariance"), path);
      l.plateaus = GetInt<int>(lj.at("plateaus"), "plateaus");
      l.chi2 = lj.at("chi2").get<double>();
      l.dof = GetInt<int>(lj.at("dof"), "dof");
      a.lever_arm = l;
    }
    if (j.contains("scope")) {
      std::array<std::array<ParamScope, kNumParams>, 2> scope{};
      for (Sensor s : kSensors) {
        const Json& sj = j.at("scope").at(SensorName(s));
        for (int i = 0; i < kNumParams; ++i) {
          scope[static_cast<int>(s)][i] = FromName<ParamScope>(
              sj.at(ParamNames()[i]).get<std::string>(), kParamScopeNames, "scope", path);
        }
      }
      a.scope = scope;
    }
    if (j.contains("g_sensitivity")) {
      std::array<ParamPolynomial, kNumGSensitivity> g;
      for (int i = 0; i < kNumGSensitivity; ++i) {
        const std::string name = GSensitivityNames()[i];
        g[i] = ToPolynomial(j.at("g_sensitivity").at(name), path, "g_sensitivity." + name);
      }
      a.g_sensitivity = std::move(g);
    }
    return a;
  });
}

// ---------------------------------------------------------------- truth
SensorParams TruthArtifact::Evaluate(Sensor sensor, double temp_c) const {
  const double dt = temp_c - t_ref_c;
  ParamVector theta;
  for (int i = 0; i < kNumParams; ++i) {
    const auto& c = coeffs[static_cast<int>(sensor)][i];
    theta[i] = c[0] + dt * (c[1] + dt * (c[2] + dt * c[3]));
  }
  return SensorParams::FromVector(theta);
}

std::string FormatTruth(const TruthArtifact& a) {
  Json j;
  j["format"] = FormatTag("truth", kTruthVersion);
  j["t_ref_c"] = a.t_ref_c;
  j["gravity_mps2"] = a.gravity_mps2;
  j["rate_hz"] = a.rate_hz;
  j["units"] = Units(a.units);
  for (Sensor s : kSensors) {
    Json sj = Json::object();
    Json coeffs = Json::object();
    for (int i = 0; i < kNumParams; ++i) {
      coeffs[ParamNames()[i]] = a.coeffs[static_cast<int>(s)][i];
    }
    sj["coeffs"] = std::move(coeffs);
    sj["noise_density_per_sqrt_hz"] = Vec(a.noise_density[static_cast<int>(s)]);
    j[SensorName(s)] = std::move(sj);
  }
  Json plateaus = Json::array();
  for (const auto& p : a.plateaus) {
    plateaus.push_back(Json{{"setpoint_c", p.setpoint_c},
                            {"temp_c", p.temp_c},
                            {"accel", Params(p.params[0])},
                            {"gyro", Params(p.params[1])}});
  }
  j["plateaus"] = std::move(plateaus);
  CheckFinite(j, "truth");
  return Dump(j);
}

TruthArtifact ParseTruth(const std::string& text, const std::string& path) {
  const Json j = ParseJson(text, path, "truth", kTruthVersion);
  return Guard(path, [&] {
    TruthArtifact a;
    a.t_ref_c = j.at("t_ref_c").get<double>();
    a.gravity_mps2 = j.at("gravity_mps2").get<double>();
    a.rate_hz = j.at("rate_hz").get<double>();
    a.units = ToUnits(j.at("units"));
    for (Sensor s : kSensors) {
      const Json& sj = j.at(SensorName(s));
      for (int i = 0; i < kNumParams; ++i) {
        a.coeffs[static_cast<int>(s)][i] =
            sj.at("coeffs").at(ParamNames()[i]).get<std::array<double, 4>>();
      }
      a.noise_density[static_cast<int>(s)] =
          ToFixedVec<3>(sj.at("noise_density_per_sqrt_hz"), path);
    }
    for (const Json& pj : j.at("plateaus")) {
      TruthArtifact::PlateauTruth p;
      p.setpoint_c = pj.at("setpoint_c").get<double>();
      p.temp_c = pj.at("temp_c").get<double>();
      p.params[0] = ToParams(pj.at("accel"));
      p.params[1] = ToParams(pj.at("gyro"));
      a.plateaus.push_back(p);
    }
    return a;
  });
}

// ---------------------------------------------------------------- files
void WritePlateaus(const PlateausArtifact& a, const std::string& path) {
  WriteFileAtomic(path, FormatPlateaus(a));
}
PlateausArtifact ReadPlateaus(const std::string& path) { return ParsePlateaus(ReadFile(path), path); }
void WriteFit(const FitArtifact& a, const std::string& path) { WriteFileAtomic(path, FormatFit(a)); }
FitArtifact ReadFit(const std::string& path) { return ParseFit(ReadFile(path), path); }
void WriteModel(const ThermalModel& a, const std::string& path) {
  WriteFileAtomic(path, FormatModel(a));
}
ThermalModel ReadModel(const std::string& path) { return ParseModel(ReadFile(path), path); }
void WriteTruth(const TruthArtifact& a, const std::string& path) {
  WriteFileAtomic(path, FormatTruth(a));
}
TruthArtifact ReadTruth(const std::string& path) { return ParseTruth(ReadFile(path), path); }

}  // namespace chambercal
