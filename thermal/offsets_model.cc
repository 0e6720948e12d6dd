#include "thermal/offsets_model.h"

#include <cmath>

#include "core/error.h"
#include "core/text_util.h"
#include "fit/offsets_fit.h"

namespace chambercal {
namespace {

bool IsOffset(int param) { return param >= kBx && param <= kBz; }

// The gauge every plateau fit of an offsets fit.json has (both sensors).
std::string OffsetsGauge(const FitArtifact& fit) {
  const std::string gauge = fit.plateaus.empty() ? "" : fit.plateaus[0].sensor[0].gauge;
  for (const PlateauFit& p : fit.plateaus) {
    for (const SensorFit& f : p.sensor) {
      if (f.gauge != gauge || (gauge != kOffsetsGaugeBase && gauge != kOffsetsGaugeNominal)) {
        throw Error(ErrorKind::kInput,
                    "plateau " + std::to_string(p.plateau) + " of the offsets fit has gauge '" +
                        f.gauge + "'",
                    "regenerate fit.json with `chambercal fit --mode offsets`");
      }
    }
  }
  return gauge;
}

void CheckBase(const FitArtifact& fit, const ThermalModel* base, const ThermalModel& model) {
  const bool fitted_with_base = OffsetsGauge(fit) == kOffsetsGaugeBase;
  if (fitted_with_base && !base) {
    throw Error(ErrorKind::kUsage,
                "the offsets in fit.json were fitted against a base model, which the thermal "
                "stage needs for the scales and misalignments",
                "pass the same model.json as --base-model");
  }
  if (!fitted_with_base && base) {
    throw Error(ErrorKind::kUsage,
                "the offsets in fit.json were fitted against nominal scales, not a base model",
                "re-run `chambercal fit --mode offsets --base-model ...` or drop --base-model");
  }
  if (!base) return;
  if (base->units != model.units) {
    throw Error(ErrorKind::kUsage, "the base model's units differ from fit.json's",
                "pass the base model the offsets were fitted against");
  }
  if (std::abs(base->t_ref_c - model.t_ref_c) > 1e-9) {
    throw Error(ErrorKind::kUsage,
                "the base model's t_ref_c is " + FormatDouble(base->t_ref_c) + " degC, not " +
                    FormatDouble(model.t_ref_c),
                "pass --t-ref-c " + FormatDouble(base->t_ref_c));
  }
}

// Coefficient block (i, j) of a sensor's joint covariance, or for a model
// without one the per-parameter block (i == j) and zero otherwise.
Eigen::MatrixXd CovBlock(const ThermalModel& m, Sensor s, int i, int j) {
  const int si = static_cast<int>(s);
  const auto ni = static_cast<Eigen::Index>(m.params[si][i].coeffs.size());
  const auto nj = static_cast<Eigen::Index>(m.params[si][j].coeffs.size());
  if (m.coeff_covariance[si].rows() == m.NumCoeffs(s)) {
    return m.coeff_covariance[si].block(m.CoeffIndex(s, i, 0), m.CoeffIndex(s, j, 0), ni, nj);
  }
  return i == j ? m.params[si][i].covariance : Eigen::MatrixXd::Zero(ni, nj);
}

}  // namespace

bool IsOffsetsFit(const FitArtifact& fit) { return fit.mode == kOffsetsFitMode; }

void CompleteOffsetsModel(const FitArtifact& fit, const ThermalModel* base, ThermalModel* model,
                          std::vector<std::string>* warnings) {
  CheckBase(fit, base, *model);
  const ThermalModel regressed = *model;
  std::array<std::array<ParamScope, kNumParams>, 2> scope{};
  for (Sensor s : kSensors) {
    const int si = static_cast<int>(s);
    for (int i = 0; i < kNumParams; ++i) {
      if (IsOffset(i)) {
        scope[si][i] = s == Sensor::kGyro ? ParamScope::kCalibrated : ParamScope::kDrift;
      } else if (base) {
        scope[si][i] = ParamScope::kBaseModel;
        model->params[si][i] = base->params[si][i];
      } else {
        // The value the fit held it at (the regression's mean of equal
        // values may differ from it in the last bit).
        scope[si][i] = ParamScope::kNominal;
        model->params[si][i].coeffs = {fit.plateaus.front().sensor[si].params[i]};
      }
    }
    // The regression's blocks for the offsets, the base model's for the
    // rest; the offsets and the base are independent data.
    const int n = model->NumCoeffs(s);
    Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(n, n);
    for (int i = 0; i < kNumParams; ++i) {
      for (int j = 0; j < kNumParams; ++j) {
        if (IsOffset(i) != IsOffset(j)) continue;
        const ThermalModel* from = IsOffset(i) ? &regressed : base;
        if (!from) continue;
        const Eigen::MatrixXd block = CovBlock(*from, s, i, j);
        cov.block(model->CoeffIndex(s, i, 0), model->CoeffIndex(s, j, 0), block.rows(),
                  block.cols()) = block;
      }
    }
    model->coeff_covariance[si] = cov;
  }
  model->method = ModelMethod::kOffsets;
  model->scope = scope;
  if (base && (model->t_min_c < base->t_min_c - 1e-9 || model->t_max_c > base->t_max_c + 1e-9)) {
    warnings->push_back("the ramp (" + FormatDouble(model->t_min_c) + " .. " +
                        FormatDouble(model->t_max_c) + " degC) leaves the base model's range (" +
                        FormatDouble(base->t_min_c) + " .. " + FormatDouble(base->t_max_c) +
                        " degC): its scales and misalignments are extrapolated there");
  }
}

}  // namespace chambercal
