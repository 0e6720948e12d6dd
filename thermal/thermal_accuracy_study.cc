// Monte-Carlo accuracy study of the temperature models on simulated sweeps
// with cubic truth (not a test: it prints the tables the thermal stage's
// accuracy claims are based on).
//
//   thermal_accuracy_study [--seeds N] [--scenario ideal|drift] [--criterion aic|aicc|loo|cubic]
//                          [--samples N] [--unit SEED] [--reference-free] [--seed-offset N]
//                          [--selection eb|eb-alpha|average|aic|grow]
//
// e.g. `nice thermal_accuracy_study --seeds 100 --reference-free` (about 1 s
// per seed on one core).
//
// For every noise seed: simulate 10 plateaus x 27 poses of one ADXL345 +
// ITG-3200 unit (datasets/simulator.h fast path), fit every plateau (fit
// stage, even/odd split), build the two-stage model and the joint refinement
// (same training poses), and compare the compensated output with the truth
// at 0.5 degC steps for +-1 g / +-100 deg/s on each axis. Reported per
// sensor and axis: the error curve (RMS over seeds and inputs at each
// temperature) and the model's propagated 1-sigma band, their maximum and
// RMS over temperature, and the ratio error / band.
//
// "The error the noise alone causes" is measured with an oracle: the same
// data, the same pipeline, but every polynomial given its true order (the
// highest non-zero power of the truth; no selection), refined jointly
// (maximum likelihood over the training poses, orders not grown). Its
// estimate is unbiased, so its Monte-Carlo error curve is pure noise
// propagation; each model's curve is reported as a ratio to it (maximum over
// temperature of the curve / maximum of the oracle's, RMS / RMS, and the
// largest pointwise ratio). The oracle's own propagated band is printed as a
// check of that curve (ratio ~ 1 when the band is right).
//
// Also printed: the RMS error over seeds of each of the 24 parameters at
// -40, 0, 25, 60 and 85 degC for the two-stage, joint and oracle models, the
// median time of the joint refinements, and the mean leave-one-plateau-out
// prediction RMS and order of every parameter.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <string>
#include <vector>

#include "thermal/evaluation.h"
#include "thermal/export.h"
#include "thermal/joint_fit.h"
#include "thermal/thermal_fit.h"
#include "thermal/thermal_test_util.h"

namespace chambercal {
namespace {

constexpr double kDegPerRad = 180.0 / 3.14159265358979323846;

struct Args {
  int seeds = 100;
  // Noise seeds are seed_offset + 0 .. seed_offset + seeds - 1 (the
  // simulator's noise seed is 1000 + that). The README's tables use offset
  // 0; a fresh offset checks that a result does not depend on the seed set.
  int seed_offset = 0;
  std::string scenario = "ideal";
  std::string criterion = "aic";
  int samples = 200;
  uint64_t unit = 3;
  bool reference_free = false;
  // Joint orders: "eb" (JointOptions::Selection::kEmpiricalBayes, the
  // default), "eb-alpha" (the same, ShrinkGroups::kMisalignment), "average"
  // (kJointAic with average_models), "aic" (kJointAic, the selected model
  // alone) or "grow" (kScoreGrowth).
  std::string selection = "eb";
};

double Display(Sensor s) { return s == Sensor::kAccel ? 1000.0 / kStandardGravity : kDegPerRad; }

void PrintTable(const char* name, const std::array<testing::CurveAccumulator, 2>& acc) {
  for (Sensor s : kSensors) {
    const testing::CurveAccumulator& a = acc[static_cast<int>(s)];
    const double f = Display(s);
    const Eigen::Vector3d me = a.MaxError() * f, re = a.RmsError() * f;
    const Eigen::Vector3d mb = a.MaxBand() * f, rb = a.RmsBand() * f, mr = a.MaxRatio();
    const Eigen::Vector3d ms = a.MaxSpread() * f, rs = a.RmsSpread() * f;
    std::printf(
        "%-16s %-5s %s  error max %.4f %.4f %.4f  rms %.4f %.4f %.4f | band max %.4f %.4f "
        "%.4f  rms %.4f %.4f %.4f | error/band: rms %.2f %.2f %.2f  max %.2f %.2f %.2f  "
        "pointwise max %.2f %.2f %.2f | error/noise spread: rms %.2f %.2f %.2f  max %.2f "
        "%.2f %.2f\n",
        name, SensorName(s), s == Sensor::kAccel ? "[mg]   " : "[deg/s]", me[0], me[1], me[2],
        re[0], re[1], re[2], mb[0], mb[1], mb[2], rb[0], rb[1], rb[2], re[0] / rb[0], re[1] / rb[1],
        re[2] / rb[2], me[0] / mb[0], me[1] / mb[1], me[2] / mb[2], mr[0], mr[1], mr[2],
        re[0] / rs[0], re[1] / rs[1], re[2] / rs[2], me[0] / ms[0], me[1] / ms[1], me[2] / ms[2]);
  }
}

// Error curve of `acc` against the noise-only curve `noise` (the oracle's):
// per axis, the maximum and RMS over temperature of both, their ratios, and
// the largest pointwise ratio.
void PrintNoiseRatio(const char* name, const std::array<testing::CurveAccumulator, 2>& acc,
                     const std::array<testing::CurveAccumulator, 2>& noise) {
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const testing::CurveAccumulator& a = acc[si];
    const testing::CurveAccumulator& n = noise[si];
    const double f = Display(s);
    Eigen::Vector3d pointwise = Eigen::Vector3d::Zero();
    for (size_t t = 0; t < a.temp_c.size(); ++t) {
      pointwise = pointwise.cwiseMax(a.Error(t).cwiseQuotient(n.Error(t)));
    }
    const Eigen::Vector3d me = a.MaxError() * f, re = a.RmsError() * f;
    const Eigen::Vector3d mn = n.MaxError() * f, rn = n.RmsError() * f;
    std::printf(
        "%-16s %-5s %s  max %.4f %.4f %.4f (noise %.4f %.4f %.4f, ratio %.3f %.3f %.3f)  "
        "rms %.4f %.4f %.4f (noise %.4f %.4f %.4f, ratio %.3f %.3f %.3f)  pointwise max ratio "
        "%.3f %.3f %.3f\n",
        name, SensorName(s), s == Sensor::kAccel ? "[mg]   " : "[deg/s]", me[0], me[1], me[2],
        mn[0], mn[1], mn[2], me[0] / mn[0], me[1] / mn[1], me[2] / mn[2], re[0], re[1], re[2],
        rn[0], rn[1], rn[2], re[0] / rn[0], re[1] / rn[1], re[2] / rn[2], pointwise[0],
        pointwise[1], pointwise[2]);
  }
}

using testing::TrueOrders;

constexpr std::array<double, 5> kParamTemps = {-40, 0, 25, 60, 85};

// Squared parameter errors at kParamTemps, summed over seeds, in display
// units: k in ppm of the nominal, b in mg or deg/s, alpha in microradians.
struct ParamErrors {
  std::array<std::array<std::array<double, kParamTemps.size()>, kNumParams>, 2> sq{};
  void Add(const ThermalModel& m, const TruthArtifact& truth) {
    for (Sensor s : kSensors) {
      const int si = static_cast<int>(s);
      const SensorParams nominal = truth.Evaluate(s, truth.t_ref_c);
      for (size_t t = 0; t < kParamTemps.size(); ++t) {
        const ParamVector e =
            m.Evaluate(s, kParamTemps[t]).ToVector() - truth.Evaluate(s, kParamTemps[t]).ToVector();
        for (int i = 0; i < kNumParams; ++i) {
          double v = e[i];
          if (i <= kKz) v *= 1e6 / nominal.k[i];
          if (i >= kBx && i <= kBz) v *= Display(s) / nominal.k[i - kBx];
          if (i >= kAlphaXY) v *= 1e6;
          sq[si][i][t] += v * v;
        }
      }
    }
  }
};

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Reads the command line into `a`; false (after saying why on stderr) on an
// unknown argument or a missing value.
bool ParseArgs(int argc, char** argv, Args* a) {
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    const bool takes_value = k == "--seeds" || k == "--seed-offset" || k == "--scenario" ||
                             k == "--criterion" || k == "--samples" || k == "--unit" ||
                             k == "--selection";
    if (k == "--reference-free") {
      a->reference_free = true;
      continue;
    }
    if (!takes_value) {
      std::fprintf(stderr, "unknown argument %s\n", k.c_str());
      return false;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "missing value for %s\n", k.c_str());
      return false;
    }
    const std::string v = argv[++i];
    if (k == "--seeds") a->seeds = std::atoi(v.c_str());
    if (k == "--seed-offset") a->seed_offset = std::atoi(v.c_str());
    if (k == "--scenario") a->scenario = v;
    if (k == "--criterion") a->criterion = v;
    if (k == "--samples") a->samples = std::atoi(v.c_str());
    if (k == "--unit") a->unit = std::strtoull(v.c_str(), nullptr, 10);
    if (k == "--selection") a->selection = v;
  }
  return true;
}

ThermalOptions TwoStageOptions(const Args& a) {
  ThermalOptions to;
  if (a.criterion == "aicc") to.criterion = ThermalOptions::Criterion::kAicc;
  if (a.criterion == "loo") to.criterion = ThermalOptions::Criterion::kLeaveOneOut;
  if (a.criterion == "cubic") to.fixed_order = 3;
  return to;
}

// The joint refinement's options for --selection; false on an unknown one.
bool JointOptionsFor(const std::string& selection, JointOptions* jo) {
  if (selection == "grow") jo->selection = JointOptions::Selection::kScoreGrowth;
  if (selection == "average" || selection == "aic") {
    jo->selection = JointOptions::Selection::kJointAic;
    jo->average_models = selection == "average";
  }
  if (selection == "eb-alpha") jo->shrink_groups = JointOptions::ShrinkGroups::kMisalignment;
  return selection == "eb" || selection == "eb-alpha" || selection == "grow" ||
         selection == "aic" || selection == "average";
}

// The models fitted to one simulated sweep, and the joint refinements' times.
struct SeedModels {
  testing::Sweep sweep;
  ThermalModel two_stage, joint, oracle_two_stage, oracle;
  std::optional<ThermalModel> reference_free;  // with --reference-free
  double t_joint = 0, t_oracle = 0, t_free = 0;
};

// Simulates noise seed `seed` and fits every model to it. With
// --criterion first, the orders the two-stage fit selects for seed 0 are
// kept (in `to`) for every later seed.
SeedModels RunSeed(const Args& a, const JointOptions& jo, int seed, ThermalOptions* to) {
  SeedModels r;
  const uint64_t noise_seed = 1000 + static_cast<uint64_t>(a.seed_offset + seed);
  r.sweep =
      a.scenario == "drift"
          ? testing::SimulateDriftSweep(a.unit, noise_seed, testing::TenPlateaus(), a.samples, 3.0)
          : testing::SimulateSweep(a.unit, noise_seed, testing::TenPlateaus(), a.samples);
  const FitArtifact fit = testing::FitSweep(r.sweep.plateaus);
  r.two_stage = FitThermalModel(*to, fit, nullptr);
  if (seed == 0 && a.criterion == "first") {
    std::array<std::array<int, kNumParams>, 2> o;
    for (int s = 0; s < 2; ++s)
      for (int i = 0; i < kNumParams; ++i) o[s][i] = r.two_stage.params[s][i].order;
    to->orders = o;
  }
  JointSummary js;
  r.joint = RefineThermalModel(jo, r.sweep.plateaus, &fit, r.two_stage, &js);
  r.t_joint = js.seconds;
  // The oracle: true orders, joint maximum likelihood, no order growth.
  ThermalOptions oracle_options;
  oracle_options.orders = TrueOrders(r.sweep.truth);
  r.oracle_two_stage = FitThermalModel(oracle_options, fit, nullptr);
  JointOptions oracle_joint;
  oracle_joint.grow_orders = false;
  r.oracle = RefineThermalModel(oracle_joint, r.sweep.plateaus, &fit, r.oracle_two_stage, &js);
  r.t_oracle = js.seconds;
  if (a.reference_free) {
    JointOptions rf;
    rf.mode = JointOptions::Mode::kReferenceFree;
    rf.selection = jo.selection;
    rf.average_models = jo.average_models;
    rf.shrink_groups = jo.shrink_groups;
    r.reference_free = RefineThermalModel(rf, r.sweep.plateaus, &fit, r.two_stage, &js);
    r.t_free = js.seconds;
  }
  return r;
}

// Everything the tables are computed from, summed over seeds.
struct StudyResults {
  std::array<testing::CurveAccumulator, 2> two, joint, free, oracle, oracle_two;
  ParamErrors p_two, p_joint, p_oracle;
  std::vector<double> t_joint, t_free, t_oracle;
  // Means over seeds of the two-stage leave-one-out RMS and of the orders.
  std::array<std::array<double, kNumParams>, 2> loo{}, order_sum{}, joint_order_sum{};
  // Paired per-seed mean squared error (joint - two-stage), summed over axes.
  std::array<double, 2> d_sum{0, 0}, d_sq{0, 0};
};

void Accumulate(const SeedModels& m, int seeds, StudyResults* r) {
  const TruthArtifact& truth = m.sweep.truth;
  r->t_joint.push_back(m.t_joint);
  r->t_oracle.push_back(m.t_oracle);
  r->p_two.Add(m.two_stage, truth);
  r->p_joint.Add(m.joint, truth);
  r->p_oracle.Add(m.oracle, truth);
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const AccuracyCurve c2 = CompareWithTruth(m.two_stage, truth, s, AccuracyOptions{});
    const AccuracyCurve cj = CompareWithTruth(m.joint, truth, s, AccuracyOptions{});
    r->two[si].Add(c2);
    r->joint[si].Add(cj);
    r->oracle[si].Add(CompareWithTruth(m.oracle, truth, s, AccuracyOptions{}));
    r->oracle_two[si].Add(CompareWithTruth(m.oracle_two_stage, truth, s, AccuracyOptions{}));
    const double d = cj.RmsError().squaredNorm() - c2.RmsError().squaredNorm();
    r->d_sum[si] += d;
    r->d_sq[si] += d * d;
    for (int i = 0; i < kNumParams; ++i) {
      r->loo[si][i] += m.two_stage.params[si][i].loo_rms / seeds;
      r->order_sum[si][i] += static_cast<double>(m.two_stage.params[si][i].order) / seeds;
      r->joint_order_sum[si][i] += static_cast<double>(m.joint.params[si][i].order) / seeds;
    }
  }
  if (m.reference_free) {
    r->t_free.push_back(m.t_free);
    AccuracyOptions ao;
    ao.upper_triangular_gauge = true;
    r->free[0].Add(CompareWithTruth(*m.reference_free, truth, Sensor::kAccel, ao));
    r->free[1].Add(CompareWithTruth(*m.reference_free, truth, Sensor::kGyro, AccuracyOptions{}));
  }
}

// The seed-0 joint model's export summary for each autopilot format.
void PrintExports(const ThermalModel& joint) {
  ExportOptions eo;
  eo.counts_per_si = {256.0 / kStandardGravity, 14.375 * kDegPerRad};
  for (ExportFormat f : {ExportFormat::kPx4, ExportFormat::kArduPilot}) {
    eo.format = f;
    ExportSummary es;
    FormatExport(joint, eo, &es);
    std::printf("seed 0 joint model, %s\n", es.BriefReport().c_str());
  }
}

// Error curves and bands, their ratio to the oracle's, and the paired
// joint - two-stage difference.
void PrintCurves(const Args& a, const StudyResults& r) {
  std::printf(
      "\nerror curve = RMS over seeds and the 6 inputs at each temperature; band = the "
      "model's propagated 1-sigma, same RMS\n");
  PrintTable("two-stage", r.two);
  PrintTable("joint", r.joint);
  PrintTable("oracle", r.oracle);
  if (a.reference_free) PrintTable("ref-free joint", r.free);
  std::printf(
      "\nerror curve against the noise-only curve (the oracle's: true orders, joint, same "
      "data); target ratio <= 1.2\n");
  PrintNoiseRatio("two-stage", r.two, r.oracle);
  PrintNoiseRatio("joint", r.joint, r.oracle);
  PrintNoiseRatio("oracle two-stage", r.oracle_two, r.oracle);
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    const double mean = r.d_sum[si] / a.seeds;
    const double se = std::sqrt(std::max(0.0, r.d_sq[si] / a.seeds - mean * mean) / a.seeds);
    const double f = Display(s) * Display(s);
    std::printf(
        "%s: mean (joint - two-stage) squared RMS error over axes %.4g +- %.4g %s^2 "
        "(negative: joint better)\n",
        SensorName(s), mean * f, se * f, s == Sensor::kAccel ? "mg" : "(deg/s)");
  }
}

// RMS parameter errors at kParamTemps, and per sensor how many of them the
// joint refinement makes worse than the two-stage fit.
void PrintParamErrors(const Args& a, const StudyResults& r) {
  std::printf(
      "\nRMS parameter error over seeds, two-stage / joint / oracle (k: ppm, b: mg or deg/s, "
      "alpha: urad)\n  %-5s %-9s",
      "", "");
  for (double t : kParamTemps) std::printf(" | %27.0f degC", t);
  std::printf("\n");
  const double n = a.seeds;
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    for (int i = 0; i < kNumParams; ++i) {
      std::printf("  %-5s %-9s", SensorName(s), ParamNames()[i]);
      for (size_t t = 0; t < kParamTemps.size(); ++t) {
        std::printf(" | %9.4g %9.4g %9.4g", std::sqrt(r.p_two.sq[si][i][t] / n),
                    std::sqrt(r.p_joint.sq[si][i][t] / n), std::sqrt(r.p_oracle.sq[si][i][t] / n));
      }
      std::printf("\n");
    }
  }
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    int worse = 0, cells = 0;
    double worst = 0;
    for (int i = 0; i < kNumParams; ++i) {
      for (size_t t = 0; t < kParamTemps.size(); ++t) {
        if (r.p_two.sq[si][i][t] == 0) continue;
        const double ratio = std::sqrt(r.p_joint.sq[si][i][t] / r.p_two.sq[si][i][t]);
        ++cells;
        if (ratio > 1) ++worse;
        worst = std::max(worst, ratio);
      }
    }
    std::printf("%s: joint/two-stage RMS parameter error > 1 in %d of %d cells, largest %.3f\n",
                SensorName(s), worse, cells, worst);
  }
}

// Median refinement times, then the mean leave-one-out RMS and orders of
// every parameter next to its true order.
void PrintTimesAndOrders(const Args& a, const StudyResults& r) {
  std::printf("\njoint refinement median %.3f s per sweep (oracle %.3f s)", Median(r.t_joint),
              Median(r.t_oracle));
  if (a.reference_free) std::printf(", reference-free median %.3f s per sweep", Median(r.t_free));
  std::printf(
      "\n\nleave-one-plateau-out prediction RMS per parameter (two-stage, mean over seeds; "
      "mean order; joint mean order; true order)\n");
  const auto true_orders =
      TrueOrders(testing::SimulateSweep(a.unit, 1000, testing::TenPlateaus(), 2).truth);
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    for (int i = 0; i < kNumParams; ++i) {
      std::printf("  %-5s %-9s %.4g  (order %.2f; joint %.2f; true %d)\n", SensorName(s),
                  ParamNames()[i], r.loo[si][i], r.order_sum[si][i], r.joint_order_sum[si][i],
                  true_orders[si][i]);
    }
  }
}

int Main(int argc, char** argv) {
  Args a;
  if (!ParseArgs(argc, argv, &a)) return 2;
  ThermalOptions to = TwoStageOptions(a);
  std::printf(
      "scenario %s, criterion %s, joint %s, %d seeds from offset %d, unit %llu, %d samples per "
      "pose\n",
      a.scenario.c_str(), a.criterion.c_str(), a.selection.c_str(), a.seeds, a.seed_offset,
      static_cast<unsigned long long>(a.unit), a.samples);
  JointOptions jo;
  if (!JointOptionsFor(a.selection, &jo)) {
    std::fprintf(stderr, "unknown --selection %s\n", a.selection.c_str());
    return 2;
  }
  StudyResults r;
  for (int seed = 0; seed < a.seeds; ++seed) {
    const SeedModels m = RunSeed(a, jo, seed, &to);
    Accumulate(m, a.seeds, &r);
    if (seed == 0) PrintExports(m.joint);
  }
  PrintCurves(a, r);
  PrintParamErrors(a, r);
  PrintTimesAndOrders(a, r);
  return 0;
}

}  // namespace
}  // namespace chambercal

int main(int argc, char** argv) { return chambercal::Main(argc, argv); }
