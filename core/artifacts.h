// The JSON artifacts passed between stages, as C++ types.
//
// Every artifact carries "format": "chambercal/<kind>/<version>". Readers
// refuse another kind (an artifact of another stage passed by mistake) and an
// unknown version with an error naming the file. Writers refuse NaN/Inf (an
// artifact never carries a non-finite number) and write atomically. Output is
// deterministic: same values, same bytes.
#pragma once

#include <Eigen/Core>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/pose_plan.h"
#include "core/sensor_model.h"

namespace chambercal {

// ---------------------------------------------------------------- plateaus
// Statistics of one settled pose (all samples of one contiguous run of a pose id).
struct PoseStats {
  int pose = -1;              // pose plan id
  long long n_samples = 0;
  double t_start_s = 0, t_end_s = 0;
  double temp_c = 0;          // mean sensor temperature over the pose
  // Per sensor (index by Sensor): sample mean and sample covariance of the
  // raw output, in the log's units. The covariance of the mean is cov / n for
  // white noise.
  std::array<Eigen::Vector3d, 2> mean{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  std::array<Eigen::Matrix3d, 2> cov{Eigen::Matrix3d::Zero(), Eigen::Matrix3d::Zero()};
  // Appended (written only when > 0): bad log lines skipped between the
  // run's rows (ingest --bad-rows skip); the run keeps its good rows.
  long long bad_rows = 0;
};

// Overlapping Allan deviation of one sensor's three axes from a static interval.
struct AllanCurve {
  std::vector<double> tau_s;
  std::array<std::vector<double>, 3> adev;   // output units, per axis
  Eigen::Vector3d white_noise_density = Eigen::Vector3d::Zero();  // output units/sqrt(Hz)
  Eigen::Vector3d bias_instability = Eigen::Vector3d::Zero();     // output units
};

struct NoiseStats {
  double t_start_s = 0, t_end_s = 0;   // the static interval used
  std::array<AllanCurve, 2> sensor;
};

// Gyroscope output while the unit moves between two consecutive static
// intervals of a plateau (reference-free mode, no pose column): every sample
// from the last sample of poses[from] to the first sample of poses[to], so
// that integrating it spans the whole rotation between the two poses.
// A plateau's place in the sweep: the first, or not colder (heating) or
// colder (cooling) than the one before. Text in the artifacts: "first",
// "heating", "cooling".
enum class PlateauDirection { kFirst, kHeating, kCooling };
const char* PlateauDirectionName(PlateauDirection direction);
// Parses the artifact text; returns false for anything else.
bool ParsePlateauDirection(std::string_view text, PlateauDirection* direction);
// The direction of each plateau from its temperature and the previous one's.
std::vector<PlateauDirection> PlateauDirections(const std::vector<double>& temps_c);

struct MotionSegment {
  int from = -1, to = -1;  // indices into Plateau::poses
  std::vector<double> t_s;
  std::array<std::vector<double>, 3> gyro;  // raw gyroscope output, log units
};

struct Plateau {
  int index = 0;
  double temp_c = 0;                  // mean sensor temperature over its poses
  double temp_min_c = 0, temp_max_c = 0;
  double t_start_s = 0, t_end_s = 0;
  PlateauDirection direction = PlateauDirection::kFirst;
  std::vector<PoseStats> poses;
  std::optional<NoiseStats> noise;
  // Appended fields (written only when not at their default, so artifacts
  // without them keep their bytes):
  // false when the log has no temperature (temp_c fields are then 0).
  bool temp_known = true;
  // Reference-free mode: motion between consecutive static intervals.
  std::vector<MotionSegment> motion;
};

// A log line that was not read as a row (IngestSummary::bad_rows_listed).
struct BadRow {
  std::string file;
  long long line = 0;  // 1-based
  int column = 0;      // 1-based byte column of the problem, 0 = the line
  std::string reason;  // a key of IngestSummary::bad_rows
  std::string message;
};

// Why ingest left a settled pose run out of its plateau's poses (so out of
// every fit); its rows are counted in IngestSummary::rejected under the
// reason's text. Text: "clipped", "pose_label".
//   kClipped   an axis sat at the extreme of the log's observed range
//              (ingest::IngestOptions::detect_clipping);
//   kPoseLabel its mean did not match its label's plan pose under the
//              profile's nominal calibration (IngestOptions::check_pose_labels).
enum class PoseExclusion { kClipped, kPoseLabel };
const char* PoseExclusionName(PoseExclusion reason);
bool ParsePoseExclusion(const std::string& name, PoseExclusion* reason);

// One axis of a clipped run: the log column ("ax" .. "gz") and the value it
// sat at (log units).
struct ClippedAxis {
  std::string axis;
  double value = 0;
};

// A settled pose run left out (IngestSummary::excluded_poses).
struct ExcludedPose {
  PoseExclusion reason = PoseExclusion::kClipped;
  int plateau = -1;  // the plateau it lay in (-1: a plateau left with no pose)
  int pose = -1;     // its label
  long long n_samples = 0;
  double t_start_s = 0, t_end_s = 0;
  // kPoseLabel: the plan pose whose nominal reading is nearest to its means
  // (its own label when no pose is nearer: a log of another plan).
  int best_match = -1;
  // kClipped: the axes that sat at an extreme.
  std::vector<ClippedAxis> clipped;
};

// One excluded run as text: "plateau 0 pose 8 (t 251.3-254.3 s): pose label,
// matches pose 5" or "... clipped gx 28750, gy 28750".
std::string ExcludedPoseText(const ExcludedPose& e);
// The runs as one line: "3 pose runs (clipped 2, pose_label 1): <the first
// max_listed by ExcludedPoseText, '; '-separated>[; ...]"; the part before
// ':' alone when max_listed is 0.
std::string ExcludedPosesText(const std::vector<ExcludedPose>& excluded, size_t max_listed = 5);

struct IngestSummary {
  std::vector<std::string> files;
  long long rows_read = 0;            // data rows seen
  long long rows_used = 0;            // rows that entered a pose statistic
  std::map<std::string, long long> rejected;  // reason -> rows
  double duration_s = 0;
  double rate_hz = 0;
  // Appended (written only when non-empty): what the reader assumed or
  // noticed (standard gravity used, time gaps, unmatched intervals, ...).
  std::vector<std::string> notes;
  // Appended (written only when non-empty): data lines of the logs that are
  // not rows, so not in rows_read: bad lines skipped (ingest --bad-rows
  // skip) and a last line cut short at the end of a file. Lines per reason
  // ("too_few_fields", "too_many_fields", "not_a_number", "non_finite",
  // "bad_pose_id", "binary_data", "cut_short_last_line"), and the first
  // ones in file order (at most 10).
  std::map<std::string, long long> bad_rows;
  std::vector<BadRow> bad_rows_listed;
  // Appended (written only when non-empty): settled pose runs left out of
  // the plateaus' poses, in time order.
  std::vector<ExcludedPose> excluded_poses;
};

struct PlateausArtifact {
  std::string unit_id;
  std::string sensor_profile;
  std::map<std::string, std::string> metadata;  // the log's "# key: value" lines
  std::array<std::string, 2> units{"counts", "counts"};  // output unit per sensor
  double gravity_mps2 = 0;
  PosePlan plan;
  std::vector<Plateau> plateaus;
  // Decimated sensor temperature over the whole log, for the report.
  std::vector<double> trace_t_s, trace_temp_c;
  IngestSummary summary;
  // Appended (written only when non-empty): chamber air temperature at the
  // trace times, when the log has a chamber_c column.
  std::vector<double> trace_chamber_c;
  // Appended (written only when one is non-zero): the device ids of the
  // accelerometer and the gyroscope (a PX4 ULog's device_id), 0 = unknown.
  std::array<uint32_t, 2> device_ids{0, 0};
  // Appended (written only when >= 0): the log's IMU instance (an ArduPilot
  // DataFlash IMU message's I, which INS_TCAL<I + 1> calibrates), -1 = unknown.
  int imu_instance = -1;
};

// The data lines that were not rows as one line: "3 not read (not_a_number
// 2, too_few_fields 1; a.csv:12:5 not_a_number, a.csv:40:1 ...)", the counts
// per reason and the lines listed ("..." when more were not listed).
std::string BadRowsText(const std::map<std::string, long long>& counts,
                        const std::vector<BadRow>& listed);

// ---------------------------------------------------------------- fit
struct PoseResidual {
  int pose = -1;
  bool train = true;
  bool outlier = false;
  // Calibrated minus true value in the platform frame, SI units
  // (m/s^2 or rad/s), and the same before calibration (nominal K, zero b and
  // alpha from the sensor profile).
  Eigen::Vector3d residual_si = Eigen::Vector3d::Zero();
  Eigen::Vector3d raw_residual_si = Eigen::Vector3d::Zero();
  // Appended fields (fit stage, reference-free mode and robust loss):
  // "pose": the residual of one pose (known orientation: calibrated minus
  // true input; reference-free accelerometer: calibrated vector minus gravity
  // along it, i.e. (|a| - g) a / |a|; reference-free gyroscope at a static
  // pose: the calibrated rate at rest). "motion": reference-free gyroscope,
  // the gravity direction seen after the motion that ends at `pose` minus the
  // one predicted by integrating the calibrated rate from the previous static
  // pose (unit vectors, rad for small angles).
  std::string kind = "pose";
  // residual_si and raw_residual_si in `unit`: "mg" (accelerometer), "deg/s"
  // (gyroscope pose) or "deg" (motion).
  std::string unit;
  Eigen::Vector3d residual = Eigen::Vector3d::Zero();
  Eigen::Vector3d raw_residual = Eigen::Vector3d::Zero();
  // Whitened size of the residual in standard deviations (RMS over its
  // components) and the robust-loss weight it had in the fit (1 without a
  // robust loss, 0 for test poses).
  double rho = 0;
  double weight = 1;
};

// One pose's studentized leave-one-out residual (fit/consistency.h): the
// whitened error of predicting the pose from a fit without it,
// chi-square(3) distributed under a correct model.
struct PoseDiscrepancy {
  int pose = -1;
  bool train = true;
  double t2 = 0;
  double p_value = 1;  // P(chi-square(3) >= t2)
};

// SensorFit::status of a converged fit whose chi-square is far above what
// its noise allows (fit/consistency.h).
inline constexpr const char* kStatusInconsistent = "inconsistent";
// SensorFit::status of a sensor whose parameters the plateau's poses cannot
// determine (converged = false, SensorFit::reason says why); the plateau's
// other sensor is still fitted.
inline constexpr const char* kStatusNotDetermined = "not_determined";

// What a known-orientation accelerometer fit did with the centripetal
// specific force w x (w x r) of its spinning poses (r: the sensor's offset
// from the rate-table axis, fit/static_fit.h LeverArm): kNone, no spinning
// poses; kEstimated, r fitted with the 12 parameters; kExcluded, the
// spinning poses left out of the fit; kIgnored, r taken as zero.
enum class LeverArmUse { kNone, kEstimated, kExcluded, kIgnored };
const char* LeverArmUseName(LeverArmUse use);
// "lever arm r = (30.04, 20.20, 9.96) mm, sigma (0.22, 0.22, 0.29)": r and
// its 1 sigma per component, for summaries.
std::string LeverArmText(const Eigen::Vector3d& r_m, const Eigen::Matrix3d& covariance);

struct LeverArmFit {
  LeverArmUse use = LeverArmUse::kNone;
  Eigen::Vector3d r_m = Eigen::Vector3d::Zero();       // platform frame [m], kEstimated
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // of r_m [m^2]
  int spinning_poses = 0;  // spinning poses of the plateau (all of them left out: kExcluded)
};

// What a known-orientation gyroscope fit did with the g-sensitivity K_g of
// omega_meas = K inv(T) omega + K_g f + b (f the specific force at the pose,
// platform frame; fit/g_sensitivity.h): kNone, not applicable (the
// accelerometer, reference-free mode); kEstimated, fitted with the 12
// parameters; kNotDetermined, the static training poses' specific forces do
// not span 3-D (K_g taken as 0); kOff, the paper's 12-parameter model was
// asked for (K_g taken as 0).
enum class GSensitivityUse { kNone, kEstimated, kNotDetermined, kOff };
inline constexpr int kNumGSensitivity = 9;
using GSensitivityMatrix = Eigen::Matrix<double, kNumGSensitivity, kNumGSensitivity>;
// g_xx g_xy g_xz g_yx g_yy g_yz g_zx g_zy g_zz: the entries of K_g row by
// row (row = gyro axis, column = specific-force axis).
const std::array<const char*, kNumGSensitivity>& GSensitivityNames();
// K_g referred to the gyro's input in deg/s per g (9.80665 m/s^2):
// c inv(M) K_g with M = K inv(T) of `gyro` (the rate error it causes), and
// its row-major covariance (K_g's propagated through kron(c inv(M), I)).
Eigen::Matrix3d GSensitivityDpsPerG(const Eigen::Matrix3d& k_g, const SensorParams& gyro);
GSensitivityMatrix GSensitivityCovDpsPerG(const GSensitivityMatrix& covariance,
                                          const SensorParams& gyro);
// Row-major index (0..8) of the entry of `g` largest in magnitude.
int LargestGSensitivityEntry(const Eigen::Matrix3d& g);
// "g-sensitivity max |K_g| 0.101 deg/s/g (g_zz, sigma 0.002), diagonal
// (0.100, 0.099, 0.101)": input-referred, for summaries.
std::string GSensitivityText(const Eigen::Matrix3d& k_g, const GSensitivityMatrix& covariance,
                             const SensorParams& gyro);

struct GSensitivityFit {
  GSensitivityUse use = GSensitivityUse::kNone;
  Eigen::Matrix3d k_g = Eigen::Matrix3d::Zero();               // output units per m/s^2, kEstimated
  GSensitivityMatrix covariance = GSensitivityMatrix::Zero();  // of the row-major entries
};

// The nonlinearity check of a known-orientation fit (fit/nonlinearity.h):
// per output axis a, the second-order scale term c_a of
//   y_a = (M s + b)_a + c_a (M s)_a^2
// estimated at the linear fit's solution, over the range the training poses
// cover. Nonlinearity: the largest deviation of c_a u^2 from its best
// (minimax) straight line over an input range of width R, |c_a| R^2 / 8,
// as a percentage of R, i.e. 100 c_a R / 8 (signed as c_a).
struct AxisNonlinearity {
  double quadratic = 0;      // c_a [1 / output unit]
  double quadratic_std = 0;  // its 1 sigma
  double range = 0;          // R: max - min of (M s)_a over the training poses [output units]
  double pct = 0;            // 100 c_a R / 8 [% of R]
  double pct_std = 0;
  double z = 0;              // c_a / sigma
  double p_value = 1;        // two-sided, P(|N(0, 1)| >= |z|)
  bool significant = false;  // p_value < NonlinearityFit::p_threshold / 3
};

struct NonlinearityFit {
  // False-alarm probability of the check per sensor fit (each axis is tested
  // at a third of it).
  double p_threshold = 0;
  std::array<AxisNonlinearity, 3> axis;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // of (c_x, c_y, c_z)
  bool AnySignificant() const {
    return axis[0].significant || axis[1].significant || axis[2].significant;
  }
};

struct SensorFit {
  // "converged", "inconsistent" (converged, but failed the consistency gate)
  // or the reason the solver did not converge.
  std::string status;
  bool converged = false;
  int iterations = 0;
  double cost = 0;             // final objective value (chi-square)
  ParamVector params = ParamVector::Zero();
  ParamMatrix covariance = ParamMatrix::Zero();
  ParamMatrix crb = ParamMatrix::Zero();  // Cramer-Rao bound at the estimate
  std::vector<PoseResidual> residuals;
  double rms_train_si = 0, rms_test_si = 0;       // after calibration
  double rms_raw_train_si = 0, rms_raw_test_si = 0;  // before calibration
  // Appended fields (fit stage):
  // Reference-free mode: the gauge that fixes what the data cannot
  // determine (empty in known-orientation mode), and the parameters it holds
  // at zero (their covariance and bound rows are zero).
  std::string gauge;
  std::vector<std::string> fixed_params;
  // Correlation matrix of the estimate (covariance scaled to unit diagonal;
  // zero rows for fixed parameters) and sqrt(covariance_ii / crb_ii).
  ParamMatrix correlation = ParamMatrix::Zero();
  ParamVector std_over_crb = ParamVector::Zero();
  // Where the noise of the Cramer-Rao bound comes from: "profile" (noise
  // density x sqrt(rate) of the sensor profile) or "pooled" (the pose
  // samples' own covariance).
  std::string crb_noise;
  // The rms_* values above in residual_unit ("mg", "deg/s", or "deg" for
  // reference-free gyroscope motions). Known orientation: per-axis RMS of the
  // pose residuals; reference-free accelerometer: RMS of |a| - g;
  // reference-free gyroscope: RMS of the motion mismatch angle.
  std::string residual_unit;
  double rms_train = 0, rms_test = 0, rms_raw_train = 0, rms_raw_test = 0;
  // Known orientation: per-axis RMS of the leave-one-out prediction errors
  // of the training poses (each predicted by the fit without it: the
  // cross-validated error of the delivered calibration), and the RMS the
  // noise model predicts for them; SI and residual_unit. Negative: not
  // computed (reference-free mode), and not written.
  double rms_cv_si = -1, rms_cv_expected_si = -1, rms_cv = -1, rms_cv_expected = -1;
  // Degrees of freedom of the training fit (residual components minus free
  // parameters); chi-square = cost.
  int dof = 0;
  // Robust loss used ("none", "huber", "cauchy"), its scale [sigma], the
  // IRLS passes run, and the pose ids flagged as outliers (rho above the
  // outlier threshold), train and test.
  std::string robust_loss = "none";
  double robust_scale_sigma = 0;
  int robust_iterations = 0;
  std::vector<int> outliers;
  // Robust estimate of the training residuals' size relative to the noise
  // model (median rho over its Gaussian value, at least 1); outliers are
  // poses with rho above the outlier threshold times this. Reference-free
  // gyroscope: of the motion residuals.
  double residual_scale = 1;
  // Consistency gate (fit/consistency.h; written only when it ran, i.e.
  // p_value >= 0): the training chi-square with unit weights, its upper-tail
  // probability with `dof` degrees of freedom, and the poses with the
  // largest studentized leave-one-out residual, largest first.
  double chi2 = 0;
  double p_value = -1;
  std::vector<PoseDiscrepancy> worst_poses;
  // Why the sensor is not_determined, and what to add (written only then).
  std::string reason;
  // Known-orientation accelerometer with spinning poses (written only then).
  // When estimated, `covariance` and `crb` are the 12 parameters' marginal
  // ones (r a nuisance parameter) and dof counts r's 3 parameters.
  LeverArmFit lever_arm;
  // Known-orientation gyroscope (written only when estimated). When
  // estimated, `covariance` and `crb` are the 12 parameters' marginal ones
  // (K_g a nuisance parameter) and dof counts K_g's 9 parameters.
  GSensitivityFit g_sensitivity;
  // Known orientation, written only when computed (fit/nonlinearity.h).
  std::optional<NonlinearityFit> nonlinearity;
};

// The consistency gate's result of a fit as one line: chi2/dof, chi2, dof,
// p and the worst poses, e.g. "chi2/dof 12.3 (chi2 850 on 69 dof), p 1.2e-40;
// worst poses by studentized leave-one-out t2 (3 dof): 8 (train) 412, ...".
std::string ConsistencyText(const SensorFit& fit);

struct PlateauFit {
  int plateau = 0;
  double temp_c = 0;
  PlateauDirection direction = PlateauDirection::kFirst;
  std::array<SensorFit, 2> sensor;
};

struct FitArtifact {
  std::string unit_id;
  std::string mode = "known_orientation";
  std::array<std::string, 2> units{"counts", "counts"};
  double gravity_mps2 = 0;
  std::vector<PlateauFit> plateaus;
};

// ---------------------------------------------------------------- model
// One parameter as a polynomial in (temp_c - t_ref_c).
struct ParamPolynomial {
  int order = 0;
  std::vector<double> coeffs;       // c0 + c1 dT + c2 dT^2 + ...
  Eigen::MatrixXd covariance;       // of coeffs
  double loo_rms = 0;               // leave-one-plateau-out prediction RMS
  double chi2 = 0;                  // weighted residual sum of squares
  int dof = 0;

  double Evaluate(double dt) const;
  // 1-sigma standard deviation of the fitted value at dt.
  double StdDev(double dt) const;
};

// Heating-minus-cooling difference of one parameter at one temperature
// where both branches of a sweep overlap (appended to the model artifact).
struct HysteresisPoint {
  double temp_c = 0;
  double difference = 0;  // heating branch minus cooling branch, the parameter's units
  double std_dev = 0;     // 1-sigma of the difference (the branches are independent)
  double z = 0;           // difference / std_dev (0 when std_dev is 0)
};

struct ParamHysteresis {
  std::vector<HysteresisPoint> points;  // at the overlap temperatures
  double max_abs_z = 0;
  bool significant = false;  // max_abs_z > HysteresisReport::z_threshold
};

// Both branches of a sweep fitted on their own (thermal/thermal_fit.h).
struct HysteresisReport {
  std::vector<int> heating_plateaus, cooling_plateaus;  // plateau indices per branch
  double overlap_min_c = 0, overlap_max_c = 0;          // temperatures both branches cover
  double z_threshold = 0;
  int significant_params = 0;  // parameters (of 24) with a significant difference
  std::array<std::array<ParamHysteresis, kNumParams>, 2> params;
};

// How a temperature model was made (model.json "method"): per-plateau fits
// regressed on temperature (thermal/thermal_fit.h), refined over all poses
// at once (thermal/joint_fit.h), or a constant (temperature-independent)
// model of a single plateau or a narrow sweep, or the offsets-only model of a
// still ramp log (fit --mode offsets: only the offsets were estimated, see
// ThermalModel::scope).
enum class ModelMethod { kTwoStage, kJoint, kConstant, kOffsets };
// Plateaus a model is fitted to (model.json "branch"): all, or one branch.
enum class ModelBranch { kPooled, kHeating, kCooling };
// The joint refinement's pose inputs (model.json joint.mode).
enum class JointMode { kKnownOrientation, kReferenceFree };
// The rule that chose the joint refinement's polynomial orders
// (joint.<sensor>.selection; kUnrecorded: absent, as in older models).
enum class JointOrderRule {
  kUnrecorded,
  kStart,
  kEmpiricalBayes,
  kJointAic,
  kJointAicAverage,
  kScoreGrowth
};
// Where an offsets-only model's parameter comes from (model.json "scope"):
//   kCalibrated  estimated from this log (gyroscope offsets: absolute);
//   kDrift       only its change with temperature estimated; its level
//                (its mean over the log) is the reference's (accelerometer
//                offsets, fit/offsets_fit.h);
//   kBaseModel   copied from an earlier full calibration's model;
//   kNominal     the sensor profile's nominal value: not calibrated.
// Text: "calibrated", "drift", "base_model", "nominal".
enum class ParamScope { kCalibrated, kDrift, kBaseModel, kNominal };
const char* ParamScopeName(ParamScope s);
// Their names in model.json ("two_stage", "offsets", "heating", "reference_free",
// "joint_aic_average", ...; "" for kUnrecorded).
const char* ModelMethodName(ModelMethod m);
const char* ModelBranchName(ModelBranch b);
const char* JointModeName(JointMode m);
const char* JointOrderRuleName(JointOrderRule r);

// How one sensor's joint refinement went (thermal/joint_fit.h).
struct JointSensorReport {
  std::string status;       // solver status ("converged", ...)
  bool converged = false;
  int iterations = 0;
  double initial_chi2 = 0;  // weighted residual sum of squares at the two-stage start
  double chi2 = 0;          // ... at the solution
  int residuals = 0;
  int coefficients = 0;     // free polynomial coefficients
  int nuisance = 0;         // per-pose attitude parameters (reference-free)
  int dof = 0;              // residuals - coefficients - nuisance
  double covariance_scale = 1;  // factor applied to the inverse Fisher information
  // How the polynomial orders were chosen (JointOptions::selection):
  // empirical Bayes, joint AIC (with or without averaging), score growth
  // (also the fallback when the largest model is not determined), or the
  // start's (the two-stage orders kept: a constant model or selection
  // switched off).
  JointOrderRule selection = JointOrderRule::kUnrecorded;
};

struct JointReport {
  JointMode mode = JointMode::kKnownOrientation;
  std::vector<std::string> gauge_fixed;  // accelerometer parameters held at 0 (reference-free)
  int plateaus = 0, poses = 0;
  std::array<JointSensorReport, 2> sensor;
};

// The sweep's lever arm (model.json): one r for every plateau (geometry, not
// temperature), the inverse-covariance weighted mean of the plateau fits'
// estimates, with the chi-square of their scatter about it (3 (n - 1) dof).
struct SweepLeverArm {
  Eigen::Vector3d r_m = Eigen::Vector3d::Zero();
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  int plateaus = 0;  // plateau fits that estimated r
  double chi2 = 0;
  int dof = 0;
};

struct ThermalModel {
  std::string unit_id;
  std::array<std::string, 2> units{"counts", "counts"};
  double t_ref_c = 25;
  double t_min_c = 0, t_max_c = 0;  // validity range (the fitted plateaus)
  std::string criterion;            // order selection criterion used
  std::array<std::array<ParamPolynomial, kNumParams>, 2> params;

  SensorParams Evaluate(Sensor sensor, double temp_c) const;

  // Appended fields (model artifacts without them read with these defaults).
  ModelMethod method = ModelMethod::kTwoStage;
  ModelBranch branch = ModelBranch::kPooled;
  // Per sensor: covariance of all coefficients of the 12 polynomials at once,
  // ordered by parameter (eq. 5 order), then power (CoeffIndex). Empty when
  // unknown; then only the per-parameter blocks (ParamPolynomial::covariance)
  // are known.
  std::array<Eigen::MatrixXd, 2> coeff_covariance;
  std::optional<HysteresisReport> hysteresis;
  std::optional<JointReport> joint;
  std::optional<SweepLeverArm> lever_arm;
  // Offsets-only models (method kOffsets): per sensor and parameter (eq. 5
  // order), what was calibrated. Absent: every parameter calibrated.
  std::optional<std::array<std::array<ParamScope, kNumParams>, 2>> scope;
  // The gyroscope's g-sensitivity K_g (output units per m/s^2): one
  // polynomial per entry, g_xx g_xy ... g_zz (GSensitivityNames), each with
  // its coefficient covariance; absent when the plateau fits did not
  // estimate it (then K_g = 0).
  std::optional<std::array<ParamPolynomial, kNumGSensitivity>> g_sensitivity;
  // K_g at temp_c (zero without g_sensitivity).
  Eigen::Matrix3d GSensitivityAt(double temp_c) const;
  // Per sensor: why the sweep does not determine it (its fits were
  // not_determined at every plateau), empty when it is modelled. A sensor
  // not determined has no polynomials (params empty, NumCoeffs 0); model.json
  // writes {"status": "not_determined", "reason": ...} in place of its
  // parameters (only then, so other models keep their bytes).
  std::array<std::string, 2> not_determined_reason;
  bool Determined(Sensor sensor) const {
    return not_determined_reason[static_cast<int>(sensor)].empty();
  }

  // Index of coefficient `power` of parameter `param` in coeff_covariance.
  int CoeffIndex(Sensor sensor, int param, int power) const;
  int NumCoeffs(Sensor sensor) const;
};

// Throws kInput naming `path` when a sensor of `model` is not determined:
// `what` (e.g. "export --format px4") needs both sensors' calibration.
void RequireDeterminedSensors(const ThermalModel& model, const std::string& path,
                              const std::string& what);

// ---------------------------------------------------------------- truth
// Written by `simulate`: the exact model the synthetic data came from.
struct TruthArtifact {
  double t_ref_c = 25;
  double gravity_mps2 = 0;
  double rate_hz = 0;
  std::array<std::string, 2> units{"counts", "counts"};
  // Cubic coefficients per sensor and parameter, in (temp_c - t_ref_c).
  std::array<std::array<std::array<double, 4>, kNumParams>, 2> coeffs{};
  // White noise density per sensor and axis, output units / sqrt(Hz).
  std::array<Eigen::Vector3d, 2> noise_density{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  struct PlateauTruth {
    double setpoint_c = 0;
    double temp_c = 0;                 // mean sensor temperature during its poses
    std::array<ParamVector, 2> params;
  };
  std::vector<PlateauTruth> plateaus;

  SensorParams Evaluate(Sensor sensor, double temp_c) const;
};

// ---------------------------------------------------------------- I/O
// Each Write* validates (finite numbers) and writes atomically; each Read*
// checks the format tag. All throw chambercal::Error.
void WritePlateaus(const PlateausArtifact& a, const std::string& path);
PlateausArtifact ReadPlateaus(const std::string& path);
void WriteFit(const FitArtifact& a, const std::string& path);
FitArtifact ReadFit(const std::string& path);
void WriteModel(const ThermalModel& a, const std::string& path);
ThermalModel ReadModel(const std::string& path);
void WriteTruth(const TruthArtifact& a, const std::string& path);
TruthArtifact ReadTruth(const std::string& path);

// Serialisation to and from text (used by the file functions and the fuzzers).
std::string FormatPlateaus(const PlateausArtifact& a);
PlateausArtifact ParsePlateaus(const std::string& text, const std::string& path);
std::string FormatFit(const FitArtifact& a);
FitArtifact ParseFit(const std::string& text, const std::string& path);
std::string FormatModel(const ThermalModel& a);
ThermalModel ParseModel(const std::string& text, const std::string& path);
std::string FormatTruth(const TruthArtifact& a);
TruthArtifact ParseTruth(const std::string& text, const std::string& path);

}  // namespace chambercal
