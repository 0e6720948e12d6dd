#include "core/artifacts.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "core/error.h"
#include "core/pose_plan.h"

namespace chambercal {
namespace {

PlateausArtifact SamplePlateaus() {
  PlateausArtifact a;
  a.unit_id = "unit-1";
  a.sensor_profile = "adxl345_itg3200";
  a.metadata["sensor"] = "x";
  a.gravity_mps2 = 9.81;
  a.plan = DefaultPosePlan(100);
  Plateau p;
  p.index = 0;
  p.temp_c = 25.1;
  p.direction = PlateauDirection::kFirst;
  PoseStats s;
  s.pose = 3;
  s.n_samples = 400;
  s.mean[0] = Eigen::Vector3d(1, 2, 3);
  s.cov[0] = Eigen::Matrix3d::Identity() * 0.1;
  p.poses.push_back(s);
  a.plateaus.push_back(p);
  a.trace_t_s = {0, 1};
  a.trace_temp_c = {20, 21};
  a.summary.rejected["saturated"] = 2;
  return a;
}

TEST(Artifacts, PlateausRoundTripIsByteIdentical) {
  const std::string text = FormatPlateaus(SamplePlateaus());
  const PlateausArtifact back = ParsePlateaus(text, "p.json");
  EXPECT_EQ(FormatPlateaus(back), text);
  EXPECT_EQ(back.plateaus[0].poses[0].mean[0], Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(back.summary.rejected.at("saturated"), 2);
  EXPECT_EQ(back.plan.poses.size(), 27u);
}

// The plateau direction is an enum inside and one of three words in the
// artifact; any other word is refused with the field named.
TEST(Artifacts, PlateauDirectionTextRoundTrips) {
  PlateausArtifact a = SamplePlateaus();
  a.plateaus[0].direction = PlateauDirection::kCooling;
  const std::string text = FormatPlateaus(a);
  EXPECT_NE(text.find("\"direction\": \"cooling\""), std::string::npos);
  EXPECT_EQ(ParsePlateaus(text, "p.json").plateaus[0].direction, PlateauDirection::kCooling);
  std::string bad = text;
  bad.replace(bad.find("\"cooling\""), 9, "\"warming\"");
  try {
    ParsePlateaus(bad, "p.json");
    ADD_FAILURE() << "an unknown direction was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("direction"), std::string::npos) << e.what();
  }
  EXPECT_EQ(
      PlateauDirections({20, 30, 30, 10}),
      (std::vector<PlateauDirection>{PlateauDirection::kFirst, PlateauDirection::kHeating,
                                     PlateauDirection::kHeating, PlateauDirection::kCooling}));
}

// Excluded poses are written only when there are any (the bytes of an
// artifact without them do not change) and read back as written.
TEST(Artifacts, ExcludedPosesRoundTrip) {
  PlateausArtifact a = SamplePlateaus();
  EXPECT_EQ(FormatPlateaus(a).find("excluded_poses"), std::string::npos);
  ExcludedPose clipped;
  clipped.reason = PoseExclusion::kClipped;
  clipped.plateau = 0;
  clipped.pose = 6;
  clipped.n_samples = 400;
  clipped.t_start_s = 948;
  clipped.t_end_s = 951.99;
  clipped.clipped = {{"gx", 28750}};
  ExcludedPose label;
  label.reason = PoseExclusion::kPoseLabel;
  label.pose = 8;
  label.best_match = 5;
  a.summary.excluded_poses = {clipped, label};
  const std::string text = FormatPlateaus(a);
  const PlateausArtifact back = ParsePlateaus(text, "p.json");
  EXPECT_EQ(FormatPlateaus(back), text);
  ASSERT_EQ(back.summary.excluded_poses.size(), 2u);
  EXPECT_EQ(ExcludedPoseText(back.summary.excluded_poses[0]),
            "plateau 0 pose 6 (t 948.0-952.0 s): clipped gx 28750");
  EXPECT_EQ(ExcludedPoseText(back.summary.excluded_poses[1]),
            "plateau -1 pose 8 (t 0.0-0.0 s): pose label, matches pose 5");
  EXPECT_EQ(ExcludedPosesText(back.summary.excluded_poses, 0),
            "2 pose runs (clipped 1, pose_label 1)");
  std::string bad = text;
  bad.replace(bad.find("\"pose_label\""), 12, "\"mislabels\"");
  EXPECT_THROW(ParsePlateaus(bad, "p.json"), Error);
}

// The optional nonlinearity object is written only when computed and reads
// back to the same bytes.
TEST(Artifacts, FitNonlinearityRoundTripIsByteIdentical) {
  FitArtifact a;
  a.unit_id = "unit-1";
  a.gravity_mps2 = 9.81;
  a.plateaus.resize(1);
  const std::string without = FormatFit(a);
  EXPECT_EQ(without.find("nonlinearity"), std::string::npos);
  NonlinearityFit n;
  n.p_threshold = 1e-6;
  n.axis[2] = {1.5e-5, 3e-7, 512, 0.096, 0.0019, 50, 0, true};
  n.covariance = Eigen::Matrix3d::Identity() * 9e-14;
  a.plateaus[0].sensor[1].nonlinearity = n;
  const std::string text = FormatFit(a);
  const FitArtifact back = ParseFit(text, "f.json");
  ASSERT_TRUE(back.plateaus[0].sensor[1].nonlinearity.has_value());
  EXPECT_FALSE(back.plateaus[0].sensor[0].nonlinearity.has_value());
  EXPECT_TRUE(back.plateaus[0].sensor[1].nonlinearity->axis[2].significant);
  EXPECT_EQ(back.plateaus[0].sensor[1].nonlinearity->axis[2].range, 512);
  EXPECT_EQ(FormatFit(back), text);
}

// An offsets-only model's scope round-trips; a model without one has no
// "scope" key (older models keep their bytes); an unknown scope name is an
// input error.
TEST(Artifacts, ModelScopeRoundTripIsByteIdentical) {
  ThermalModel m;
  m.unit_id = "unit-1";
  for (auto& sensor : m.params) {
    for (ParamPolynomial& p : sensor) {
      p.coeffs = {1.0};
      p.covariance = Eigen::MatrixXd::Zero(1, 1);
    }
  }
  EXPECT_EQ(FormatModel(m).find("scope"), std::string::npos);
  m.method = ModelMethod::kOffsets;
  std::array<std::array<ParamScope, kNumParams>, 2> scope{};
  for (auto& s : scope) s.fill(ParamScope::kNominal);
  scope[0][kBz] = ParamScope::kDrift;
  scope[1][kBx] = ParamScope::kCalibrated;
  scope[1][kKy] = ParamScope::kBaseModel;
  m.scope = scope;
  const std::string text = FormatModel(m);
  EXPECT_NE(text.find("\"method\": \"offsets\""), std::string::npos) << text;
  const ThermalModel back = ParseModel(text, "m.json");
  ASSERT_TRUE(back.scope.has_value());
  EXPECT_EQ(*back.scope, scope);
  EXPECT_EQ(back.method, ModelMethod::kOffsets);
  EXPECT_EQ(FormatModel(back), text);
  std::string bad = text;
  bad.replace(bad.find("\"base_model\""), 12, "\"calibratd\"");
  EXPECT_THROW(ParseModel(bad, "m.json"), Error);
}

TEST(Artifacts, RefusesArtifactOfAnotherStage) {
  const std::string text = FormatPlateaus(SamplePlateaus());
  try {
    ParseFit(text, "p.json");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kInput);
    EXPECT_NE(std::string(e.what()).find("another stage"), std::string::npos) << e.what();
  }
}

TEST(Artifacts, RefusesUnknownVersion) {
  std::string text = FormatPlateaus(SamplePlateaus());
  text.replace(text.find("chambercal/plateaus/1"), 21, "chambercal/plateaus/9");
  EXPECT_THROW(ParsePlateaus(text, "p.json"), Error);
}

TEST(Artifacts, RefusesNonFiniteNumbers) {
  PlateausArtifact a = SamplePlateaus();
  a.plateaus[0].temp_c = std::numeric_limits<double>::quiet_NaN();
  try {
    FormatPlateaus(a);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kNumerical);
    EXPECT_NE(std::string(e.what()).find("/plateaus/0/temp_c"), std::string::npos) << e.what();
  }
}

TEST(Artifacts, MalformedJsonIsAnInputError) {
  EXPECT_THROW(ParseModel("{", "m.json"), Error);
  EXPECT_THROW(ParseModel("[]", "m.json"), Error);
  EXPECT_THROW(ParseModel("{\"format\":\"chambercal/model/1\"}", "m.json"), Error);
}

// A format string with a line break (a JSON escape) is quoted on one line:
// an error message is one line (found by the truth fuzzer).
TEST(Artifacts, FormatQuotedOnOneLine) {
  for (const char* format : {"chambercal/trut \\nah/1", "chambercal/truth/9\\n"}) {
    try {
      ParseTruth(std::string("{\"format\":\"") + format + "\"}", "t.json");
      FAIL() << "expected an error";
    } catch (const Error& e) {
      EXPECT_EQ(e.message().find('\n'), std::string::npos) << e.message();
      EXPECT_NE(e.message().find("chambercal/truth"), std::string::npos) << e.message();
    }
  }
}

TEST(Artifacts, PolynomialEvaluatesHorner) {
  ParamPolynomial p;
  p.order = 2;
  p.coeffs = {1, 2, 3};
  p.covariance = Eigen::Matrix3d::Identity();
  EXPECT_DOUBLE_EQ(p.Evaluate(2), 1 + 4 + 12);
  EXPECT_DOUBLE_EQ(p.StdDev(2), std::sqrt(1 + 4 + 16));
}

// The pose plan's errors name the column in the file's line, blanks before
// the text included.
TEST(PosePlan, ErrorColumnsCountLeadingBlanks) {
  const std::string header = "pose,up_x,up_y,up_z,rate_x_dps,rate_y_dps,rate_z_dps\n";
  const auto error_of = [](const std::string& text) {
    try {
      ParsePosePlan(text, "plan.csv");
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(error_of(header + "0,0,0,1,0,fast,0\n").find("plan.csv:2:11: "), std::string::npos);
  EXPECT_NE(error_of(header + "   0,0,0,1,0,fast,0\n").find("plan.csv:2:14: "), std::string::npos);
  EXPECT_NE(error_of(header + "\t1,1,1,0,0,0,0\n").find("plan.csv:2:4: "), std::string::npos)
      << error_of(header + "\t1,1,1,0,0,0,0\n");
  EXPECT_NE(
      error_of("  pose,up_x,upy,up_z,rate_x_dps,rate_y_dps,rate_z_dps\n").find("plan.csv:1:13: "),
      std::string::npos);
  EXPECT_EQ(error_of(header + "  0,0,0,1,0,0,0\n"), "no error");
}

// Known-angle rotation rows: read, written back in the same form, carried by
// plateaus.json; a bad row names its line (and column for a bad number).
TEST(PosePlan, RotationRows) {
  const std::string text =
      "pose,up_x,up_y,up_z,rate_x_dps,rate_y_dps,rate_z_dps\n"
      "0,0,0,1,0,0,0\n"
      "rotation,0,1,1,0,0,360\n"
      "1,0,0,1,0,0,0\n"
      "2,0,1,0,0,0,0\n"
      "rotation,1,2,1,0,0,90\n";
  const PosePlan plan = ParsePosePlan(text, "plan.csv");
  ASSERT_EQ(plan.rotations.size(), 2u);
  EXPECT_EQ(plan.rotations[1].from, 1);
  EXPECT_EQ(plan.rotations[1].to, 2);
  EXPECT_EQ(plan.rotations[1].angle_deg, 90);
  EXPECT_EQ(plan.rotations[0].axis, Eigen::Vector3d::UnitX());
  const std::string formatted = FormatPosePlan(plan);
  EXPECT_EQ(FormatPosePlan(ParsePosePlan(formatted, "p.csv")), formatted);
  PlateausArtifact a;
  a.plan = plan;
  const PlateausArtifact b = ParsePlateaus(FormatPlateaus(a), "plateaus.json");
  EXPECT_EQ(FormatPosePlan(b.plan), formatted);
  // Without rotations plateaus.json has no rotation key (older bytes).
  a.plan.rotations.clear();
  EXPECT_EQ(FormatPlateaus(a).find("pose_plan_rotations"), std::string::npos);

  const auto error_of = [&](const std::string& row) {
    try {
      ParsePosePlan(text + row, "plan.csv");
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(error_of("rotation,0,1,1,0,x,360\n").find("plan.csv:7:18: "), std::string::npos)
      << error_of("rotation,0,1,1,0,x,360\n");
  EXPECT_NE(error_of("rotation,0,9,1,0,0,360\n").find("pose 9 is not in the plan"),
            std::string::npos);
  EXPECT_NE(error_of("rotation,0,1,1,1,0,360\n").find("axis has norm"), std::string::npos);
  // A body turn of +90 deg about x brings +y up where +z was (up_to =
  // Exp(-angle axis) up_from); -90 deg brings -y up.
  EXPECT_NE(error_of("rotation,0,2,1,0,0,-90\n").find("does not give pose 2"), std::string::npos);
  EXPECT_EQ(error_of("rotation,0,2,1,0,0,90\n"), "no error");
}

}  // namespace
}  // namespace chambercal
