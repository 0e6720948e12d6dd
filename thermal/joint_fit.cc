#include "thermal/joint_fit.h"

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <Eigen/SparseCore>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include "core/error.h"
#include "core/gravity.h"
#include "core/text_util.h"
#include "fit/fit_stage.h"
#include "fit/fit_util.h"
#include "thermal/cholmod_solve.h"
#include "thermal/compensator.h"
#include "thermal/joint_problem.h"
#include "thermal/order_selection.h"

namespace chambercal {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

using fit_internal::Floored;
using fit_internal::PooledCovariance;
using fit_internal::Whitener;
using thermal_internal::JointSelection;
using thermal_internal::Observation;
using thermal_internal::RefitAttitudes;
using thermal_internal::SelectJointOrders;
using thermal_internal::SensorProblem;

std::string PlateauName(const Plateau& p) { return "plateau " + std::to_string(p.index); }

// Columns `cols` of a sparse matrix, in that order.
Eigen::SparseMatrix<double> SelectColumns(const Eigen::SparseMatrix<double>& m,
                                          const std::vector<int>& cols) {
  std::vector<Eigen::Triplet<double>> trip;
  for (size_t k = 0; k < cols.size(); ++k) {
    for (Eigen::SparseMatrix<double>::InnerIterator it(m, cols[k]); it; ++it) {
      trip.emplace_back(static_cast<int>(it.row()), static_cast<int>(k), it.value());
    }
  }
  Eigen::SparseMatrix<double> out(m.rows(), static_cast<Eigen::Index>(cols.size()));
  out.setFromTriplets(trip.begin(), trip.end());
  return out;
}

// Score (Lagrange multiplier) statistic of adding each candidate column of
// `jac` to the columns `keep`, at residual r orthogonal to the kept columns:
// (a^T r)^2 / (a^T a - a^T J inv(J^T J) J^T a), with CHOLMOD on the kept
// normal equations. 0 for a candidate the kept columns explain.
std::vector<double> ScoreTests(const Eigen::SparseMatrix<double>& jac, const std::vector<int>& keep,
                               const std::vector<int>& candidates, const Eigen::VectorXd& r) {
  const Eigen::SparseMatrix<double> j = SelectColumns(jac, keep);
  const Eigen::SparseMatrix<double> a = SelectColumns(jac, candidates);
  const Eigen::SparseMatrix<double> h = (j.transpose() * j).pruned();
  Eigen::VectorXd d(h.cols());
  for (Eigen::Index c = 0; c < h.cols(); ++c)
    d[c] = 1.0 / std::sqrt(std::max(h.coeff(c, c), 1e-300));
  const Eigen::SparseMatrix<double> hs = d.asDiagonal() * h * d.asDiagonal();
  std::vector<double> out(candidates.size(), 0.0);
  const Eigen::MatrixXd v = Eigen::MatrixXd(j.transpose() * a);
  Eigen::MatrixXd hs_inv_dv;
  if (CholmodSolveSpd(hs, Eigen::MatrixXd(d.asDiagonal() * v), &hs_inv_dv) != CholmodStatus::kOk) {
    return out;
  }
  const Eigen::MatrixXd w = d.asDiagonal() * hs_inv_dv;
  for (size_t k = 0; k < candidates.size(); ++k) {
    const Eigen::VectorXd ak = a.col(static_cast<Eigen::Index>(k));
    const double denom =
        ak.squaredNorm() -
        v.col(static_cast<Eigen::Index>(k)).dot(w.col(static_cast<Eigen::Index>(k)));
    if (!(denom > 1e-12 * ak.squaredNorm())) continue;
    const double g = ak.dot(r);
    out[k] = g * g / denom;
  }
  return out;
}

}  // namespace

std::string JointSummary::BriefReport() const {
  std::ostringstream s;
  s << "joint refinement (" << JointModeName(mode) << "): " << plateaus << " plateaus";
  for (Sensor which : kSensors) {
    const JointSensorSummary& q = sensor[static_cast<int>(which)];
    s << "; " << SensorName(which) << " " << q.poses << " poses, " << q.coefficients
      << " coefficients";
    if (q.nuisance) s << " + " << q.nuisance << " attitude parameters";
    if (q.prior_to_error[0] > -1 || q.prior_to_error[3] > -1 || q.prior_to_error[6] > -1) {
      s << " (empirical-Bayes shrinkage, effective "
        << FormatDouble(std::round(q.effective_coefficients * 10) / 10)
        << "; prior / error by power 1..3:";
      constexpr const char* kFamily[3] = {"k", "b", "alpha"};
      for (int f = 0; f < 3; ++f) {
        if (q.prior_to_error[3 * f] < 0) continue;
        s << " " << kFamily[f];
        for (int k = 0; k < 3 && q.prior_to_error[3 * f + k] >= 0; ++k) {
          s << (k ? "/" : " ") << FormatDouble(std::round(q.prior_to_error[3 * f + k] * 10) / 10);
        }
      }
      s << ")";
    } else if (q.averaged_models > 1) {
      s << " (average of " << q.averaged_models << " models by joint AIC, selected weight "
        << FormatDouble(std::round(q.selected_weight * 1000) / 1000) << ", effective "
        << FormatDouble(std::round(q.effective_coefficients * 10) / 10) << ")";
    } else if (q.averaged_models == 1) {
      s << " (joint AIC, " << q.selection_steps << " steps; orders: " << q.order_increases
        << " raised, " << q.order_decreases << " lowered)";
    } else if (q.order_increases || q.order_decreases) {
      s << " (orders: " << q.order_increases << " raised, " << q.order_decreases << " lowered)";
    }
    s << ", chi2 " << q.initial_chi2 << " -> " << q.chi2 << " (" << q.status << ", " << q.iterations
      << " iterations, " << q.solve_seconds << " s + covariance " << q.covariance_seconds << " s)";
  }
  for (const auto& w : warnings) s << "\n  warning: " << w;
  return s.str();
}

Eigen::MatrixXd CoefficientCovarianceFromJacobian(const Eigen::SparseMatrix<double>& jacobian,
                                                  int num_coeffs) {
  const Eigen::Index n = jacobian.cols();
  if (num_coeffs < 0 || num_coeffs > n) {
    throw Error(ErrorKind::kInternal, "num_coeffs out of range");
  }
  const Eigen::SparseMatrix<double> h = (jacobian.transpose() * jacobian).pruned();
  // Jacobi scaling: unit diagonal, so the factorisation does not depend on
  // the units of the unknowns (counts, radians, scaled coefficients).
  Eigen::VectorXd d(n);
  for (Eigen::Index c = 0; c < n; ++c) {
    const double hc = h.coeff(c, c);
    if (!(hc > 0)) {
      throw Error(ErrorKind::kNumerical,
                  "unknown " + std::to_string(c) + " does not enter the residuals",
                  "the poses do not determine every coefficient");
    }
    d[c] = 1.0 / std::sqrt(hc);
  }
  const Eigen::SparseMatrix<double> hs = d.asDiagonal() * h * d.asDiagonal();
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(n, num_coeffs);
  for (int c = 0; c < num_coeffs; ++c) rhs(c, c) = 1.0;
  Eigen::MatrixXd cols;
  const CholmodStatus status = CholmodSolveSpd(hs, rhs, &cols);
  if (status == CholmodStatus::kNotPositiveDefinite) {
    throw Error(ErrorKind::kNumerical,
                "the information matrix is singular (coefficients not determined)",
                "add plateaus or poses, or lower the polynomial orders");
  }
  if (status != CholmodStatus::kOk || !cols.allFinite()) {
    throw Error(ErrorKind::kNumerical, "covariance solve failed",
                "the information matrix is (nearly) singular");
  }
  const Eigen::VectorXd dc = d.head(num_coeffs);
  Eigen::MatrixXd cov = dc.asDiagonal() * cols.topRows(num_coeffs) * dc.asDiagonal();
  return 0.5 * (cov + cov.transpose());
}

namespace {

// The inputs of a refinement, checked.
struct JointInputs {
  bool reference_free = false;
  double gravity = 0;
  // Reference-free: the gauge's parameter indices and names.
  std::array<int, 3> gauge_index{-1, -1, -1};
  std::vector<std::string> gauge_names;
  std::map<int, const PlateauFit*> fit_of;  // plateau index -> its fit (fit.json)
  std::vector<const Plateau*> plateaus;     // those refined on
  bool constant = false;                    // the start is a constant model
};

// The parameter indices of a reference-free gauge: three alphas, one of each
// pair a small rotation moves together.
std::array<int, 3> GaugeIndices(const std::vector<std::string>& gauge) {
  if (gauge.size() != 3) {
    throw Error(ErrorKind::kUsage, "the reference-free gauge must name 3 misalignment angles");
  }
  std::array<int, 3> index{-1, -1, -1};
  std::set<int> pairs;
  for (size_t k = 0; k < 3; ++k) {
    const int j = ParamIndex(gauge[k]);
    if (j < kAlphaXY) {
      throw Error(ErrorKind::kUsage, "gauge parameter '" + gauge[k] + "' is not an alpha",
                  "name three of alpha_xy alpha_xz alpha_yx alpha_yz alpha_zx alpha_zy");
    }
    // A rotation about z moves alpha_yz and alpha_xz, about y alpha_zy and
    // alpha_xy, about x alpha_zx and alpha_yx.
    const int pair = (j == kAlphaYZ || j == kAlphaXZ)   ? 0
                     : (j == kAlphaZY || j == kAlphaXY) ? 1
                                                        : 2;
    pairs.insert(pair);
    index[k] = j;
  }
  if (pairs.size() != 3) {
    throw Error(ErrorKind::kUsage,
                "the gauge must hold one angle of each pair {alpha_yz, alpha_xz}, {alpha_zy, "
                "alpha_xy}, {alpha_zx, alpha_yx}",
                "e.g. alpha_xy alpha_xz alpha_yx");
  }
  return index;
}

// The plateaus to refine on, with the span guard of the two-stage model
// (thermal_fit.h); a constant start stays constant.
std::vector<const Plateau*> SelectPlateaus(const JointOptions& options, const PlateausArtifact& in,
                                           bool constant) {
  std::vector<const Plateau*> plateaus;
  for (const Plateau& p : in.plateaus) {
    if (!options.plateaus.empty() && std::find(options.plateaus.begin(), options.plateaus.end(),
                                               p.index) == options.plateaus.end()) {
      continue;
    }
    if (!p.temp_known) {
      throw Error(ErrorKind::kInput, PlateauName(p) + " has no temperature",
                  "a temperature model needs a log with a temp_c column");
    }
    plateaus.push_back(&p);
  }
  if (plateaus.empty()) {
    throw Error(ErrorKind::kInput, "joint refinement: no plateau to refine on",
                "pass the plateaus.json of the whole sweep");
  }
  double t_lo = std::numeric_limits<double>::infinity(), t_hi = -t_lo;
  for (const Plateau* p : plateaus) {
    t_lo = std::min(t_lo, p->temp_c);
    t_hi = std::max(t_hi, p->temp_c);
  }
  if (!constant && (plateaus.size() < 2 || t_hi - t_lo < options.min_span_c)) {
    throw Error(ErrorKind::kInput,
                "joint refinement: " + std::to_string(plateaus.size()) + " plateau" +
                    (plateaus.size() == 1 ? "" : "s") + " spanning " + FormatDouble(t_hi - t_lo) +
                    " degC (a temperature model needs at least 2 plateaus " +
                    FormatDouble(options.min_span_c) + " degC apart)",
                "pass the plateaus.json of the whole sweep, or write a constant model "
                "(thermal --constant)");
  }
  return plateaus;
}

JointInputs ValidateInputs(const JointOptions& options, const PlateausArtifact& in,
                           const FitArtifact* fit, const ThermalModel& start) {
  JointInputs inputs;
  inputs.reference_free = options.mode == JointOptions::Mode::kReferenceFree;
  inputs.gravity = options.gravity_mps2 > 0 ? options.gravity_mps2 : in.gravity_mps2;
  const double g = inputs.gravity;
  if (!IsEarthGravity(g)) {
    throw Error(ErrorKind::kUsage, "local gravity " + std::to_string(g) + " m/s^2 is implausible",
                "pass --gravity or --latitude-deg/--height-m to ingest, or --gravity to thermal");
  }
  for (Sensor s : kSensors) {
    if (in.units[static_cast<int>(s)] != start.units[static_cast<int>(s)]) {
      throw Error(ErrorKind::kInput,
                  std::string(SensorName(s)) + " units differ: plateaus.json has '" +
                      in.units[static_cast<int>(s)] + "', the model '" +
                      start.units[static_cast<int>(s)] + "'",
                  "pass the plateaus.json the fit and model were made from");
    }
  }
  if (inputs.reference_free) {
    inputs.gauge_index = GaugeIndices(options.gauge);
    inputs.gauge_names = options.gauge;
  }
  if (fit) {
    for (const PlateauFit& p : fit->plateaus) inputs.fit_of[p.plateau] = &p;
  }
  inputs.constant = start.method == ModelMethod::kConstant;
  inputs.plateaus = SelectPlateaus(options, in, inputs.constant);
  return inputs;
}

// The refinement of one sensor: its problem, the unknowns' current values
// and the summary it fills, in the steps RefineThermalModel runs.
class SensorRefinement {
 public:
  SensorRefinement(const JointOptions& options, const PlateausArtifact& in, const FitArtifact* fit,
                   const ThermalModel& start, const JointInputs& inputs, Sensor sensor,
                   JointSummary* sum)
      : options_(options),
        in_(in),
        fit_(fit),
        start_(start),
        inputs_(inputs),
        sensor_(sensor),
        si_(static_cast<int>(sensor)),
        attitudes_(inputs.reference_free && sensor == Sensor::kAccel),
        sum_(*sum),
        ss_(sum->sensor[si_]) {
    prob_.gravity = inputs.gravity;
  }

  // Fills out's polynomials and coefficient covariance of the sensor and
  // the sensor's report.
  void Run(ThermalModel* out, JointSensorReport* rep) {
    const auto ts = Clock::now();
    HoldParameters();
    BuildObservations();
    StartCoefficients();
    ChooseOrdersAndSolve();
    ss_.solve_seconds = Seconds(ts);
    const auto tc = Clock::now();
    const Eigen::MatrixXd cov_c = Covariance();
    ss_.covariance_seconds = Seconds(tc);
    WritePolynomials(cov_c, out);
    WriteGSensitivity(cov_c, out);
    WriteReport(rep);
  }

 private:
  std::string Name() const { return SensorName(sensor_); }

  // Held parameters: the gauge, and those the start holds (zero variance).
  void HoldParameters() {
    for (int j = 0; j < kNumParams; ++j) {
      const ParamPolynomial& p = start_.params[si_][j];
      held_[j] = p.covariance.size() > 0 && p.covariance.cwiseAbs().maxCoeff() == 0;
      prob_.fixed[j] = p;
    }
    if (attitudes_) {
      for (int j : inputs_.gauge_index) {
        held_[j] = true;
        prob_.fixed[j] = ParamPolynomial{};
        prob_.fixed[j].coeffs = {0.0};
        prob_.fixed[j].covariance = Eigen::MatrixXd::Zero(1, 1);
      }
    }
  }

  // Start parameters at a temperature, with the gauge applied.
  SensorParams StartAt(double dt) const {
    ParamVector theta;
    for (int j = 0; j < kNumParams; ++j) {
      theta[j] = held_[j] ? prob_.fixed[j].Evaluate(dt) : start_.params[si_][j].Evaluate(dt);
    }
    return SensorParams::FromVector(theta);
  }

  // The pose means of the plateaus (the training poses of fit.json with
  // PoseSelection::kTraining), whitened by their covariance.
  void BuildObservations() {
    const double floor = options_.variance_floor >= 0
                             ? options_.variance_floor
                             : (in_.units[si_] == "counts" ? 1.0 / 12.0 : 0.0);
    const bool training = fit_ && options_.poses == JointOptions::PoseSelection::kTraining;
    bool any_rate = false;
    for (const Plateau* p : inputs_.plateaus) {
      std::vector<Eigen::Matrix3d> covs;
      std::vector<long long> n_samples;
      for (const PoseStats& s : p->poses) {
        covs.push_back(s.cov[si_]);
        n_samples.push_back(s.n_samples);
      }
      const Eigen::Matrix3d pooled = PooledCovariance(covs, n_samples);
      const auto found = inputs_.fit_of.find(p->index);
      const PlateauFit* pf = found != inputs_.fit_of.end() ? found->second : nullptr;
      for (const PoseStats* pp : PosesOf(*p, pf, training)) {
        const PoseStats& ps = *pp;
        if (ps.n_samples < 1) continue;
        const Eigen::Matrix3d sample =
            options_.weighting == StaticFitOptions::Weighting::kPooled ? pooled : ps.cov[si_];
        Observation o;
        if (!MakeObservation(*p, ps, Floored(sample, floor), &o)) continue;
        if (!o.attitude && o.s.squaredNorm() > 0) any_rate = true;
        prob_.obs.push_back(o);
      }
    }
    if (prob_.obs.empty()) {
      throw Error(ErrorKind::kInput, Name() + ": no poses to refine on",
                  "check the plateaus and the train/test split");
    }
    if (sensor_ == Sensor::kGyro && !any_rate) {
      // Static poses only: K and T do not enter (zero input); refine b only.
      for (int j = 0; j < kNumParams; ++j) {
        if (j < kBx || j > kBz) held_[j] = true;
      }
      sum_.warnings.push_back(
          "gyro: no pose with a known rate, only the bias polynomials are refined (the others "
          "are the start's)");
    }
    for (const Observation& o : prob_.obs) prob_.span = std::max(prob_.span, std::abs(o.dt));
    ss_.poses = static_cast<int>(prob_.obs.size());
  }

  // One pose mean with its (floored) sample covariance; false for a pose the
  // problem does not use (a moving gyroscope pose, reference-free).
  bool MakeObservation(const Plateau& p, const PoseStats& ps, const Eigen::Matrix3d& sample,
                       Observation* o) const {
    const double g = inputs_.gravity;
    o->dt = ps.temp_c - start_.t_ref_c;
    o->y = ps.mean[si_];
    o->w = Whitener(sample / static_cast<double>(ps.n_samples));
    const int idx = in_.plan.Find(ps.pose);
    if (attitudes_) {
      o->attitude = true;
      const Eigen::Vector3d c = StartAt(o->dt).Correct(o->y);
      if (!(c.norm() > 0.5 * g)) {
        throw Error(ErrorKind::kInput,
                    PlateauName(p) + ": pose " + std::to_string(ps.pose) +
                        " does not look static (calibrated |a| = " + std::to_string(c.norm()) +
                        " m/s^2)",
                    "check the pose segmentation of ingest");
      }
      o->s = c.normalized();
      o->tangent = fit_internal::TangentBasis(o->s);
    } else if (inputs_.reference_free) {
      // Gyroscope, reference-free: the platform frame is the
      // accelerometer's gauge frame, in which a plan's rates are not
      // known; static poses (zero rate in any frame) only.
      if (idx >= 0 && !in_.plan.poses[static_cast<size_t>(idx)].IsStatic()) return false;
      o->s.setZero();
    } else if (idx >= 0) {
      const Pose& pose = in_.plan.poses[static_cast<size_t>(idx)];
      o->s = TrueInput(sensor_, pose, g);
      // The sweep's lever arm (one r for all plateaus) where the plateau
      // fits estimated it.
      if (sensor_ == Sensor::kAccel && start_.lever_arm) {
        o->s += LeverArmJacobianOf(pose) * start_.lever_arm->r_m;
      }
      // The gyroscope's g-sensitivity K_g (ThermalModel::g_sensitivity) is
      // refined with the rest: its input is the pose's specific force.
      if (sensor_ == Sensor::kGyro && start_.g_sensitivity) {
        o->f = TrueInput(Sensor::kAccel, pose, g);
        if (start_.lever_arm) o->f += LeverArmJacobianOf(pose) * start_.lever_arm->r_m;
      }
    } else {
      throw Error(ErrorKind::kInput,
                  PlateauName(p) + " has pose id " + std::to_string(ps.pose) +
                      ", which is not in the pose plan",
                  "known-orientation refinement needs every pose in the plan; use "
                  "reference-free mode for logs without pose ids");
    }
    return true;
  }

  // The poses of plateau p the refinement uses: with `training`, those the
  // plateau fit `pf` trained on; never the spinning accelerometer poses the
  // fit left out (lever arm). A sensor the plateau's poses did not determine
  // on their own (not_determined) has no split: all its poses enter. The
  // fit's pose residuals follow the plateau's poses in order (a reference-
  // free gyroscope fit lists its motion residuals first).
  std::vector<const PoseStats*> PosesOf(const Plateau& p, const PlateauFit* pf,
                                        bool training) const {
    const SensorFit* f = pf ? &pf->sensor[si_] : nullptr;
    const bool skip_spinning = f && f->lever_arm.use == LeverArmUse::kExcluded;
    std::vector<const PoseStats*> fitted;
    std::vector<int> ids;
    for (size_t k = 0; k < p.poses.size(); ++k) {
      if (skip_spinning && Spinning(p.poses[k])) continue;
      fitted.push_back(&p.poses[k]);
      ids.push_back(FitPoseId(p.poses[k], k));
    }
    if (!training || (f && f->status == kStatusNotDetermined)) return fitted;
    std::vector<const PoseResidual*> res;
    if (f) {
      for (const PoseResidual& r : f->residuals) {
        if (r.kind == "pose") res.push_back(&r);
      }
    }
    if (res.size() != fitted.size()) {
      throw Error(ErrorKind::kInput,
                  PlateauName(p) + " of plateaus.json has no matching plateau fit in fit.json",
                  "pass the fit.json made from this plateaus.json, or use all poses");
    }
    std::vector<const PoseStats*> out;
    for (size_t k = 0; k < fitted.size(); ++k) {
      if (res[k]->pose != ids[k]) {
        throw Error(ErrorKind::kInput,
                    PlateauName(p) + ": pose " + std::to_string(k) + " is id " +
                        std::to_string(ids[k]) + " in plateaus.json but " +
                        std::to_string(res[k]->pose) + " in fit.json",
                    "pass the fit.json made from this plateaus.json");
      }
      if (res[k]->train) out.push_back(fitted[k]);
    }
    return out;
  }

  // A pose of the plan that turns (its accelerometer input has a centripetal
  // part).
  bool Spinning(const PoseStats& ps) const {
    const int idx = in_.plan.Find(ps.pose);
    return idx >= 0 && !in_.plan.poses[static_cast<size_t>(idx)].IsStatic();
  }

  // Start: the two-stage coefficients (span-scaled), attitudes at u0.
  void StartCoefficients() {
    for (int j = 0; j < kNumParams; ++j) {
      if (held_[j]) continue;
      n_[j] = static_cast<int>(start_.params[si_][j].coeffs.size());
      for (int k = 0; k < n_[j]; ++k) {
        coef_[j].push_back(start_.params[si_][j].coeffs[static_cast<size_t>(k)] *
                           std::pow(prob_.span, k));
      }
    }
    // K_g (known orientation): the start's orders, no selection.
    if (sensor_ == Sensor::kGyro && start_.g_sensitivity && !inputs_.reference_free) {
      for (int e = 0; e < kNumGSensitivity; ++e) {
        const ParamPolynomial& p = (*start_.g_sensitivity)[static_cast<size_t>(e)];
        prob_.g_ncoef[e] = static_cast<int>(p.coeffs.size());
        for (int k = 0; k < prob_.g_ncoef[e]; ++k) {
          gcoef_[e].push_back(p.coeffs[static_cast<size_t>(k)] * std::pow(prob_.span, k));
        }
      }
    }
    start_n_ = n_;
    max_coeffs_ = options_.max_order + 1;
    max_coeffs_ = std::min(max_coeffs_, static_cast<int>(inputs_.plateaus.size()) - 1);
    solver_ = options_.solver;
    solver_.start_is_near_optimum = true;
  }

  // One Ipopt solve at the coefficient counts `counts`, from coef_ / att_;
  // false when the residuals cannot determine the unknowns.
  bool Solve(const std::array<int, kNumParams>& counts, bool throw_if_undetermined) {
    prob_.SetLayout(counts);
    if (att_.empty()) att_.assign(static_cast<size_t>(prob_.num_nuisance), 0.0);
    x_ = prob_.Pack(coef_, att_, gcoef_);
    const LeastSquaresProblem ls = prob_.Problem();
    if (ls.num_residuals <= ls.num_params) {
      if (!throw_if_undetermined) return false;
      throw Error(ErrorKind::kNumerical,
                  Name() + ": " + std::to_string(ls.num_residuals) +
                      " residuals cannot determine " + std::to_string(ls.num_params) + " unknowns",
                  "add plateaus or poses, or lower the polynomial orders");
    }
    const SolverSummary sol = SolveLeastSquares(solver_, ls, &x_);
    if (first_solve_) {
      ss_.initial_chi2 = 2 * sol.initial_cost;
      ss_.derivative_check_errors = sol.derivative_check_errors;
      first_solve_ = false;
    }
    ss_.iterations += sol.iterations;
    ss_.status = sol.Status();
    if (!sol.IsSolutionUsable()) {
      throw Error(ErrorKind::kNumerical, Name() + ": joint refinement failed: " + sol.BriefReport(),
                  "use the two-stage model (without --joint), or check the plateaus");
    }
    prob_.Unpack(x_, &coef_, &att_, &gcoef_);
    return true;
  }

  // The orders (JointOptions::grow_orders, selection) and the solution at
  // them.
  void ChooseOrdersAndSolve() {
    const bool select = options_.grow_orders && !inputs_.constant;
    score_growth_ = select && options_.selection == JointOptions::Selection::kScoreGrowth;
    if (select && (options_.selection == JointOptions::Selection::kJointAic ||
                   options_.selection == JointOptions::Selection::kEmpiricalBayes)) {
      std::string why = "the poses cannot determine it";
      if (!SelectOnLargestModel(&why)) {
        sum_.warnings.push_back(Name() + ": joint order selection needs the model of order " +
                                std::to_string(max_coeffs_ - 1) + ", but " + why +
                                "; orders grown by score tests from the start's instead");
        score_growth_ = true;
        for (int j = 0; j < kNumParams; ++j) {
          if (coef_[j].size() > static_cast<size_t>(start_n_[j])) {
            coef_[j].resize(static_cast<size_t>(start_n_[j]));
          }
        }
      }
    }
    rule_ = JointOrderRule::kStart;
    if (score_growth_) {
      rule_ = JointOrderRule::kScoreGrowth;
    } else if (select && options_.selection == JointOptions::Selection::kEmpiricalBayes) {
      rule_ = JointOrderRule::kEmpiricalBayes;
    } else if (select) {
      rule_ =
          options_.average_models ? JointOrderRule::kJointAicAverage : JointOrderRule::kJointAic;
    }
    for (int round = 0;; ++round) {
      if (averaged_cov_) {
        // The averaged coefficients are kept; attitudes (reference-free)
        // re-fitted to them by Gauss-Newton, pose by pose.
        prob_.SetLayout(n_);
        x_ = prob_.Pack(coef_, att_, gcoef_);
        RefitAttitudes(prob_, &x_);
        prob_.Unpack(x_, &coef_, &att_, &gcoef_);
        break;
      }
      Solve(n_, true);
      if (!score_growth_ || round >= kNumParams || !GrowByScoreTests()) break;
    }
    for (int j = 0; j < kNumParams; ++j) {
      if (n_[j] > start_n_[j]) ++ss_.order_increases;
      if (n_[j] < start_n_[j]) ++ss_.order_decreases;
    }
    ss_.residuals = 3 * static_cast<int>(prob_.obs.size());
    ss_.coefficients = prob_.num_coeffs;
    ss_.nuisance = prob_.num_nuisance;
    std::vector<int> rows, cols;
    prob_.Pattern(&rows, &cols);
    ss_.jacobian_nonzeros = static_cast<int>(rows.size());
  }

  // kJointAic / kEmpiricalBayes: the largest model, its linearisation, and
  // the selected (or shrunk) estimate on it. False, with the reason in
  // `why`, when the largest model is not determined.
  bool SelectOnLargestModel(std::string* why) {
    std::array<int, kNumParams> full_n{};
    for (int j = 0; j < kNumParams; ++j) {
      if (n_[j] > 0) full_n[j] = std::max(n_[j], max_coeffs_);
    }
    try {
      if (!Solve(full_n, false)) return false;
    } catch (const Error& err) {
      *why = err.message();
      return false;
    }
    Eigen::VectorXd r;
    Eigen::SparseMatrix<double> jac;
    if (!prob_.Linearize(x_, &r, &jac)) return false;
    try {
      const Eigen::MatrixXd cov = CoefficientCovarianceFromJacobian(jac, prob_.num_coeffs);
      Eigen::VectorXd e = cov.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
      const Eigen::MatrixXd cs = e.asDiagonal() * cov * e.asDiagonal();
      Eigen::LDLT<Eigen::MatrixXd> ldlt(cs);
      if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) {
        *why = "its information matrix is singular";
        return false;
      }
      const Eigen::MatrixXd h =
          e.asDiagonal() *
          Eigen::MatrixXd(ldlt.solve(Eigen::MatrixXd::Identity(cs.rows(), cs.cols()))) *
          e.asDiagonal();
      const Eigen::VectorXd c = Eigen::Map<const Eigen::VectorXd>(x_.data(), prob_.num_coeffs);
      const bool eb = options_.selection == JointOptions::Selection::kEmpiricalBayes;
      const JointSelection sel =
          eb ? Shrink(h, c, full_n)
             : SelectJointOrders(0.5 * (h + h.transpose()), c, prob_.col, full_n, n_,
                                 options_.grow_threshold, options_.average_models,
                                 options_.average_radius, prob_.g_first);
      ss_.selection_steps = sel.steps;
      ss_.averaged_models = sel.models;
      ss_.selected_weight = sel.selected_weight;
      ss_.effective_coefficients = sel.effective;
      const std::array<int, kNumParams> chosen = options_.average_models || eb ? full_n : sel.n;
      for (int j = 0; j < kNumParams; ++j) {
        if (prob_.col[j] < 0) continue;
        coef_[j].assign(static_cast<size_t>(chosen[j]), 0.0);
        for (int k = 0; k < chosen[j]; ++k) {
          coef_[j][static_cast<size_t>(k)] = sel.c[prob_.col[j] + k];
        }
      }
      for (int e = 0; e < kNumGSensitivity; ++e) {
        for (int k = 0; k < prob_.g_ncoef[e]; ++k) {
          gcoef_[e][static_cast<size_t>(k)] = sel.c[prob_.g_col[e] + k];
        }
      }
      if (options_.average_models || eb) averaged_cov_ = sel.cov;
      n_ = chosen;
    } catch (const Error& err) {
      *why = err.message();
      return false;
    }
    return true;
  }

  // kEmpiricalBayes on the largest model's linearisation (estimate c,
  // information h): groups family (k, b, alpha) x power (1..max_order), the
  // constants free.
  JointSelection Shrink(const Eigen::MatrixXd& h, const Eigen::VectorXd& c,
                        const std::array<int, kNumParams>& full_n) {
    std::vector<int> group(static_cast<size_t>(prob_.num_coeffs), -1);
    for (int j = 0; j < kNumParams; ++j) {
      if (prob_.col[j] < 0) continue;
      const int family = j <= kKz ? 0 : (j <= kBz ? 1 : 2);
      if (family < 2 && options_.shrink_groups == JointOptions::ShrinkGroups::kMisalignment) {
        continue;
      }
      for (int k = 1; k < full_n[j]; ++k) {
        group[static_cast<size_t>(prob_.col[j] + k)] = 3 * family + k - 1;
      }
    }
    const ShrinkageResult shrunk = EmpiricalBayesShrinkage(h, c, group);
    JointSelection sel;
    sel.c = shrunk.mean;
    sel.cov = shrunk.covariance;
    sel.effective = shrunk.effective_coefficients;
    sel.models = 0;
    sel.selected_weight = 0;
    for (size_t g = 0; g < shrunk.prior_variance.size() && g < 9; ++g) {
      if (shrunk.error_variance[g] > 0) {
        ss_.prior_to_error[g] = std::sqrt(shrunk.prior_variance[g] / shrunk.error_variance[g]);
      }
    }
    sel.n = full_n;
    return sel;
  }

  // Score test of one more power for every free parameter below the
  // highest order: with the current solution (residual r orthogonal to the
  // current Jacobian J), adding column a lowers chi2 by
  // (a^T r)^2 / (a^T a - a^T J inv(J^T J) J^T a) to first order. A power is
  // added when that exceeds grow_threshold, all such powers at once; true
  // when one was added (the caller re-solves).
  bool GrowByScoreTests() {
    std::array<int, kNumParams> grown = n_;
    std::vector<int> candidates;
    for (int j = 0; j < kNumParams; ++j) {
      if (n_[j] > 0 && n_[j] < max_coeffs_) {
        grown[j] = n_[j] + 1;
        candidates.push_back(j);
      }
    }
    if (candidates.empty()) return false;
    SensorProblem ext = prob_;
    ext.SetLayout(grown);
    Eigen::VectorXd r;
    Eigen::SparseMatrix<double> jac_ext;
    if (!ext.Linearize(ext.Pack(coef_, att_, gcoef_), &r, &jac_ext)) return false;
    std::vector<int> keep_cols, cand_cols;
    for (int c = 0; c < ext.NumParams(); ++c) {
      bool is_cand = false;
      for (int j : candidates) is_cand = is_cand || c == ext.col[j] + grown[j] - 1;
      (is_cand ? cand_cols : keep_cols).push_back(c);
    }
    const std::vector<double> scores = ScoreTests(jac_ext, keep_cols, cand_cols, r);
    bool added = false;
    for (size_t k = 0; k < candidates.size(); ++k) {
      if (scores[k] > options_.grow_threshold) {
        ++n_[candidates[k]];
        added = true;
      }
    }
    return added;
  }

  // Covariance of the coefficients (unscaled to the model's units, in the
  // problem's column layout): the coefficient block of inv(J^T J) by
  // CHOLMOD (or the averaged / shrunk one), with the chi2/dof inflation and
  // the start's between-plateau excess (JointOptions::inflate_by_chi2).
  Eigen::MatrixXd Covariance() {
    Eigen::VectorXd r;
    Eigen::SparseMatrix<double> jac;
    if (!prob_.Linearize(x_, &r, &jac)) {
      throw Error(ErrorKind::kNumerical, Name() + ": non-finite residuals at the solution");
    }
    const double chi2 = r.squaredNorm();
    ss_.chi2 = chi2;
    Eigen::MatrixXd cov_x;
    try {
      cov_x =
          averaged_cov_ ? *averaged_cov_ : CoefficientCovarianceFromJacobian(jac, prob_.num_coeffs);
    } catch (const Error& e) {
      throw Error(e.kind(), Name() + ": " + e.message(), e.hint());
    }
    dof_ = ss_.residuals - prob_.NumParams();
    // The chi2/dof inflation counts an averaged model's coefficients as the
    // weighted mean size of the models averaged (its effective number of
    // parameters; the stored coefficients of tiny weight fit little).
    if (!averaged_cov_) ss_.effective_coefficients = prob_.num_coeffs;
    const double dof_eff = ss_.residuals - prob_.num_nuisance - ss_.effective_coefficients;
    scale_ = 1;
    if (options_.inflate_by_chi2 && dof_eff > 0 && chi2 > dof_eff) scale_ = chi2 / dof_eff;
    unscale_.resize(prob_.num_coeffs);
    for (int j = 0; j < kNumParams; ++j) {
      for (int k = 0; k < prob_.ncoef[j]; ++k)
        unscale_[prob_.col[j] + k] = std::pow(prob_.span, -k);
    }
    for (int e = 0; e < kNumGSensitivity; ++e) {
      for (int k = 0; k < prob_.g_ncoef[e]; ++k)
        unscale_[prob_.g_col[e] + k] = std::pow(prob_.span, -k);
    }
    Eigen::MatrixXd cov_c = scale_ * unscale_.asDiagonal() * cov_x * unscale_.asDiagonal();
    if (options_.inflate_by_chi2) AddBetweenPlateauExcess(&cov_c);
    return cov_c;
  }

  // Between-plateau excess: the part of the start's (two-stage) covariance
  // that its chi2/dof inflation added, C_ij (1 - 1/sqrt(f_i f_j)). It is the
  // scatter of the per-plateau estimates about each polynomial beyond their
  // error bars (hysteresis, or an order the joint did not raise): an
  // absolute error of the curve that the pose-level information of the
  // joint problem cannot see, so it is added, not scaled. Only for
  // parameters whose order the joint kept.
  void AddBetweenPlateauExcess(Eigen::MatrixXd* cov_c) const {
    const Eigen::MatrixXd start_cov = CoefficientCovariance(start_, sensor_);
    std::array<double, kNumParams> f;
    for (int j = 0; j < kNumParams; ++j) {
      const ParamPolynomial& sp = start_.params[si_][j];
      f[j] = sp.dof > 0 && sp.chi2 > sp.dof ? sp.chi2 / sp.dof : 1.0;
    }
    for (int i = 0; i < kNumParams; ++i) {
      for (int j = 0; j < kNumParams; ++j) {
        if (prob_.col[i] < 0 || prob_.col[j] < 0) continue;
        if (n_[i] != start_n_[i] || n_[j] != start_n_[j]) continue;
        const double excess = 1.0 - 1.0 / std::sqrt(f[i] * f[j]);
        if (excess <= 0) continue;
        cov_c->block(prob_.col[i], prob_.col[j], n_[i], n_[j]) +=
            excess * start_cov.block(start_.CoeffIndex(sensor_, i, 0),
                                     start_.CoeffIndex(sensor_, j, 0), n_[i], n_[j]);
      }
    }
    // K_g's (its orders are the start's): each entry's own block.
    for (int e = 0; e < kNumGSensitivity; ++e) {
      if (prob_.g_ncoef[e] == 0) continue;
      const ParamPolynomial& sp = (*start_.g_sensitivity)[static_cast<size_t>(e)];
      const double excess = sp.dof > 0 && sp.chi2 > sp.dof ? 1.0 - sp.dof / sp.chi2 : 0.0;
      const int c0 = prob_.g_col[e], n = prob_.g_ncoef[e];
      cov_c->block(c0, c0, n, n) += excess * sp.covariance;
    }
  }

  // The sensor's polynomials and full coefficient covariance into `out`.
  void WritePolynomials(const Eigen::MatrixXd& cov_c, ThermalModel* out) const {
    for (int j = 0; j < kNumParams; ++j) {
      ParamPolynomial& p = out->params[si_][j];
      if (prob_.col[j] < 0) {
        p = prob_.fixed[j];
        if (!p.covariance.size()) p.covariance = Eigen::MatrixXd::Zero(1, 1);
        continue;
      }
      p.order = n_[j] - 1;
      p.coeffs.resize(static_cast<size_t>(n_[j]));
      for (int k = 0; k < n_[j]; ++k) {
        p.coeffs[static_cast<size_t>(k)] =
            coef_[j][static_cast<size_t>(k)] * unscale_[prob_.col[j] + k];
      }
      p.covariance = cov_c.block(prob_.col[j], prob_.col[j], n_[j], n_[j]);
      if (n_[j] != start_n_[j]) {
        // The two-stage regression statistics are of another order.
        p.loo_rms = 0;
        p.chi2 = 0;
        p.dof = 0;
      }
    }
    // Full coefficient covariance in the model's ordering. Held parameters
    // keep their start covariance (blocks among themselves), uncorrelated
    // with the refined ones.
    const int total = out->NumCoeffs(sensor_);
    Eigen::MatrixXd full = Eigen::MatrixXd::Zero(total, total);
    const bool start_full = start_.coeff_covariance[si_].rows() == start_.NumCoeffs(sensor_);
    const std::array<int, 3>& gauge = inputs_.gauge_index;
    for (int i = 0; i < kNumParams; ++i) {
      for (int j = 0; j < kNumParams; ++j) {
        const int ri = out->CoeffIndex(sensor_, i, 0), rj = out->CoeffIndex(sensor_, j, 0);
        const int ni = static_cast<int>(out->params[si_][i].coeffs.size());
        const int nj = static_cast<int>(out->params[si_][j].coeffs.size());
        if (prob_.col[i] >= 0 && prob_.col[j] >= 0) {
          full.block(ri, rj, ni, nj) = cov_c.block(prob_.col[i], prob_.col[j], ni, nj);
        } else if (prob_.col[i] < 0 && prob_.col[j] < 0) {
          const bool gauge_i = attitudes_ && std::count(gauge.begin(), gauge.end(), i);
          const bool gauge_j = attitudes_ && std::count(gauge.begin(), gauge.end(), j);
          if (gauge_i || gauge_j) continue;
          if (start_full) {
            full.block(ri, rj, ni, nj) = start_.coeff_covariance[si_].block(
                start_.CoeffIndex(sensor_, i, 0), start_.CoeffIndex(sensor_, j, 0), ni, nj);
          } else if (i == j) {
            full.block(ri, rj, ni, nj) = out->params[si_][i].covariance;
          }
        }
      }
    }
    out->coeff_covariance[si_] = full;
  }

  // The refined K_g polynomials (when refined) into out->g_sensitivity,
  // each with its own covariance block (the cross-covariances with the
  // other coefficients are not stored, as the two-stage model's).
  void WriteGSensitivity(const Eigen::MatrixXd& cov_c, ThermalModel* out) const {
    for (int e = 0; e < kNumGSensitivity; ++e) {
      const int n = prob_.g_ncoef[e], c0 = prob_.g_col[e];
      if (n == 0) continue;
      ParamPolynomial& p = (*out->g_sensitivity)[static_cast<size_t>(e)];
      for (int k = 0; k < n; ++k) {
        p.coeffs[static_cast<size_t>(k)] = gcoef_[e][static_cast<size_t>(k)] * unscale_[c0 + k];
      }
      p.covariance = cov_c.block(c0, c0, n, n);
    }
  }

  void WriteReport(JointSensorReport* rep) const {
    rep->status = ss_.status;
    rep->converged = true;
    rep->iterations = ss_.iterations;
    rep->initial_chi2 = ss_.initial_chi2;
    rep->chi2 = ss_.chi2;
    rep->residuals = ss_.residuals;
    rep->coefficients = ss_.coefficients;
    rep->nuisance = ss_.nuisance;
    rep->dof = dof_;
    rep->covariance_scale = scale_;
    rep->selection = rule_;
  }

  const JointOptions& options_;
  const PlateausArtifact& in_;
  const FitArtifact* fit_;
  const ThermalModel& start_;
  const JointInputs& inputs_;
  const Sensor sensor_;
  const int si_;
  const bool attitudes_;  // reference-free accelerometer: per-pose attitudes
  JointSummary& sum_;
  JointSensorSummary& ss_;

  SensorProblem prob_;
  std::array<bool, kNumParams> held_{};
  std::array<int, kNumParams> n_{}, start_n_{};  // coefficients per parameter: current, start's
  std::array<std::vector<double>, kNumParams> coef_;  // span-scaled coefficients
  thermal_internal::GCoeffs gcoef_;                   // ... of K_g (when refined)
  std::vector<double> att_, x_;                       // attitudes; all unknowns
  int max_coeffs_ = 0;
  SolverOptions solver_;
  bool first_solve_ = true;
  bool score_growth_ = false;
  // With model averaging or shrinkage: the estimate's covariance (unknowns
  // of the full layout); the estimate is not re-solved.
  std::optional<Eigen::MatrixXd> averaged_cov_;
  JointOrderRule rule_ = JointOrderRule::kStart;
  Eigen::VectorXd unscale_;  // span scaling of each coefficient column
  double scale_ = 1;         // chi2/dof inflation
  int dof_ = 0;
};

}  // namespace

ThermalModel RefineThermalModel(const JointOptions& options, const PlateausArtifact& in,
                                const FitArtifact* fit, const ThermalModel& start,
                                JointSummary* summary) {
  const auto t0 = Clock::now();
  JointSummary local;
  JointSummary& sum = summary ? *summary : local;
  sum = JointSummary{};
  sum.mode = options.mode;
  const JointInputs inputs = ValidateInputs(options, in, fit, start);
  sum.plateaus = static_cast<int>(inputs.plateaus.size());

  ThermalModel out = start;
  out.method = inputs.constant ? ModelMethod::kConstant : ModelMethod::kJoint;
  JointReport report;
  report.mode = sum.mode;
  report.gauge_fixed = inputs.gauge_names;
  report.plateaus = sum.plateaus;
  for (Sensor sensor : kSensors) {
    const int si = static_cast<int>(sensor);
    SensorRefinement(options, in, fit, start, inputs, sensor, &sum).Run(&out, &report.sensor[si]);
    report.poses = std::max(report.poses, sum.sensor[si].poses);
  }
  out.joint = report;
  sum.seconds = Seconds(t0);
  return out;
}

}  // namespace chambercal
