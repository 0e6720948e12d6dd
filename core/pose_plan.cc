#include "core/pose_plan.h"

#include <Eigen/Geometry>
#include <cmath>
#include <set>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text_util.h"

namespace chambercal {

int PosePlan::Find(int id) const {
  for (size_t i = 0; i < poses.size(); ++i) {
    if (poses[i].id == id) return static_cast<int>(i);
  }
  return -1;
}

namespace {

// A `rotation,<from>,<to>,<axis_x>,<axis_y>,<axis_z>,<angle_deg>` row
// (fields: its 7 fields, lead: the blanks before it).
PlanRotation ParseRotationRow(const std::vector<std::string_view>& fields, const std::string& path,
                              long long line_no, int lead) {
  static const char* kNames[] = {"from_pose", "to_pose", "axis_x", "axis_y", "axis_z", "angle_deg"};
  double v[6];
  int col = 1 + lead + static_cast<int>(fields[0].size()) + 1;
  for (int i = 0; i < 6; ++i) {
    if (!ParseDouble(fields[i + 1], &v[i])) {
      ThrowInput({path, line_no, col},
                 std::string("rotation field '") + kNames[i] + "' is not a finite number: '" +
                     std::string(Trim(fields[i + 1])) + "'",
                 "write rotation,<from_pose>,<to_pose>,<axis_x>,<axis_y>,<axis_z>,<angle_deg>");
    }
    col += static_cast<int>(fields[i + 1].size()) + 1;
  }
  for (int i = 0; i < 2; ++i) {
    if (v[i] != std::floor(v[i]) || v[i] < 0 || v[i] > 1e9) {
      ThrowInput({path, line_no, 1 + lead}, std::string(kNames[i]) + " must be a pose id",
                 "name the static poses before and after the turn");
    }
  }
  PlanRotation r;
  r.from = static_cast<int>(v[0]);
  r.to = static_cast<int>(v[1]);
  r.axis = Eigen::Vector3d(v[2], v[3], v[4]);
  r.angle_deg = v[5];
  return r;
}

}  // namespace

void CheckPlanRotation(const PosePlan& plan, const PlanRotation& r, const std::string& path,
                       long long line) {
  const std::string what = "rotation " + std::to_string(r.from) + " -> " + std::to_string(r.to);
  for (int id : {r.from, r.to}) {
    const int k = plan.Find(id);
    if (k < 0 || !plan.poses[static_cast<size_t>(k)].IsStatic()) {
      ThrowInput({path, line, 0},
                 what + ": pose " + std::to_string(id) +
                     (k < 0 ? " is not in the plan" : " is not static"),
                 "a known-angle rotation turns between two static poses of the plan");
    }
  }
  if (std::abs(r.axis.norm() - 1.0) > 1e-3) {
    ThrowInput({path, line, 0},
               what + ": axis has norm " + FormatDouble(r.axis.norm()) + ", expected 1",
               "give a unit axis (platform frame)");
  }
  if (!(std::abs(r.angle_deg) > 0) || std::abs(r.angle_deg) > 36000) {
    ThrowInput({path, line, 0}, what + ": angle " + FormatDouble(r.angle_deg) + " deg",
               "give the turn's angle in degrees (non-zero, at most 100 turns)");
  }
  // A vector fixed in the world (up) seen as u0 before a body turn R =
  // Exp(angle axis) is R^T u0 after it.
  const Eigen::Vector3d u0 = plan.poses[static_cast<size_t>(plan.Find(r.from))].up;
  const Eigen::Vector3d u1 = plan.poses[static_cast<size_t>(plan.Find(r.to))].up;
  const double a = r.angle_deg * 3.14159265358979323846 / 180.0;
  const Eigen::Vector3d want = Eigen::AngleAxisd(-a, r.axis.normalized()) * u0;
  if ((want - u1).norm() > 0.01) {
    ThrowInput({path, line, 0},
               what + ": turning pose " + std::to_string(r.from) + "'s up vector by " +
                   FormatDouble(r.angle_deg) + " deg about the axis does not give pose " +
                   std::to_string(r.to) + "'s",
               "check the poses, the axis (platform frame) and the angle's sign (right hand)");
  }
}

PosePlan ParsePosePlan(const std::string& text_in, const std::string& path) {
  static const char* kColumns[] = {"pose",       "up_x",       "up_y",      "up_z",
                                   "rate_x_dps", "rate_y_dps", "rate_z_dps"};
  std::string_view text = StripBom(text_in);
  PosePlan plan;
  std::set<int> ids;
  std::vector<long long> rotation_lines;
  long long line_no = 0;
  bool have_header = false;
  size_t pos = 0;
  while (pos < text.size()) {
    size_t eol = text.find('\n', pos);
    if (eol == std::string_view::npos) eol = text.size();
    const std::string_view raw = text.substr(pos, eol - pos);
    std::string_view line = Trim(raw);
    // Columns are counted in the file's line, blanks before the text included.
    const int lead = static_cast<int>(line.data() - raw.data());
    pos = eol + 1;
    ++line_no;
    if (line.empty() || line.front() == '#') continue;
    const auto fields = SplitFields(line, ',');
    if (!have_header) {
      if (fields.size() != 7) {
        ThrowInput({path, line_no, 1},
                   "pose plan header has " + std::to_string(fields.size()) + " columns, expected 7",
                   "the header must be pose,up_x,up_y,up_z,rate_x_dps,rate_y_dps,rate_z_dps");
      }
      int col = 1 + lead;
      for (int i = 0; i < 7; ++i) {
        if (Trim(fields[i]) != kColumns[i]) {
          ThrowInput({path, line_no, col},
                     "pose plan column " + std::to_string(i + 1) + " is '" +
                         std::string(Trim(fields[i])) + "', expected '" + kColumns[i] + "'",
                     "the header must be pose,up_x,up_y,up_z,rate_x_dps,rate_y_dps,rate_z_dps");
        }
        col += static_cast<int>(fields[i].size()) + 1;
      }
      have_header = true;
      continue;
    }
    if (fields.size() != 7) {
      ThrowInput({path, line_no, 1},
                 "row has " + std::to_string(fields.size()) + " fields, expected 7",
                 "fix or remove the row");
    }
    if (Trim(fields[0]) == "rotation") {
      plan.rotations.push_back(ParseRotationRow(fields, path, line_no, lead));
      rotation_lines.push_back(line_no);
      continue;
    }
    double v[7];
    int col = 1 + lead;
    for (int i = 0; i < 7; ++i) {
      if (!ParseDouble(fields[i], &v[i])) {
        ThrowInput({path, line_no, col},
                   std::string("field '") + kColumns[i] + "' is not a finite number: '" +
                       std::string(Trim(fields[i])) + "'",
                   "fix the value");
      }
      col += static_cast<int>(fields[i].size()) + 1;
    }
    Pose p;
    if (v[0] != std::floor(v[0]) || v[0] < 0 || v[0] > 1e9) {
      ThrowInput({path, line_no, 1 + lead}, "pose id must be a non-negative integer",
                 "number the poses 0, 1, 2, ...");
    }
    p.id = static_cast<int>(v[0]);
    if (!ids.insert(p.id).second) {
      ThrowInput({path, line_no, 1 + lead}, "pose id " + std::to_string(p.id) + " appears twice",
                 "give every pose its own id");
    }
    p.up = Eigen::Vector3d(v[1], v[2], v[3]);
    p.rate_dps = Eigen::Vector3d(v[4], v[5], v[6]);
    if (std::abs(p.up.norm() - 1.0) > 1e-3) {
      ThrowInput({path, line_no, lead + static_cast<int>(fields[0].size()) + 2},
                 "up vector of pose " + std::to_string(p.id) + " has norm " +
                     FormatDouble(p.up.norm()) + ", expected 1",
                 "give a unit vector (opposite to gravity, platform frame)");
    }
    p.up.normalize();
    plan.poses.push_back(p);
  }
  if (!have_header) ThrowInput({path, 0, 0}, "pose plan is empty", "write the header and one row per pose");
  if (plan.poses.empty()) ThrowInput({path, line_no, 0}, "pose plan has no poses", "add one row per pose");
  for (size_t i = 0; i < plan.rotations.size(); ++i) {
    CheckPlanRotation(plan, plan.rotations[i], path, rotation_lines[i]);
    plan.rotations[i].axis.normalize();
  }
  return plan;
}

PosePlan ReadPosePlan(const std::string& path) { return ParsePosePlan(ReadFile(path), path); }

std::string FormatPosePlan(const PosePlan& plan) {
  std::string out = "pose,up_x,up_y,up_z,rate_x_dps,rate_y_dps,rate_z_dps\n";
  for (const Pose& p : plan.poses) {
    out += std::to_string(p.id);
    for (int i = 0; i < 3; ++i) out += "," + FormatDouble(p.up[i]);
    for (int i = 0; i < 3; ++i) out += "," + FormatDouble(p.rate_dps[i]);
    out += "\n";
  }
  for (const PlanRotation& r : plan.rotations) {
    out += "rotation," + std::to_string(r.from) + "," + std::to_string(r.to);
    for (int i = 0; i < 3; ++i) out += "," + FormatDouble(r.axis[i]);
    out += "," + FormatDouble(r.angle_deg) + "\n";
  }
  return out;
}

PosePlan DefaultPosePlan(double rate_dps) {
  std::vector<Eigen::Vector3d> faces = {{1, 0, 0},  {-1, 0, 0}, {0, 1, 0},
                                        {0, -1, 0}, {0, 0, 1},  {0, 0, -1}};
  std::vector<Eigen::Vector3d> corners;
  for (int sx : {1, -1})
    for (int sy : {1, -1})
      for (int sz : {1, -1}) corners.emplace_back(sx, sy, sz);
  std::vector<Eigen::Vector3d> edges = {{1, 1, 0},  {-1, -1, 0}, {1, 0, 1},
                                        {-1, 0, -1}, {0, 1, 1},  {0, -1, -1}};
  PosePlan plan;
  auto add = [&plan](Eigen::Vector3d up, double rate) {
    Pose p;
    p.id = static_cast<int>(plan.poses.size());
    p.up = up.normalized();
    p.rate_dps = rate * p.up;
    plan.poses.push_back(p);
  };
  for (const auto& f : faces) add(f, 0);
  for (const auto& f : faces) add(f, rate_dps);
  for (const auto& c : corners) add(c, 0);
  for (const auto& e : edges) add(e, rate_dps);
  add(Eigen::Vector3d::UnitZ(), 0);
  return plan;
}

}  // namespace chambercal
