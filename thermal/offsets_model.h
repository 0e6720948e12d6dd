// The offsets-only temperature model of a still ramp log (fit --mode
// offsets, fit/offsets_fit.h): the thermal stage's two-stage regression
// (thermal_fit.h: per-parameter weighted polynomial fit, order selection,
// covariance) of the plateaus' offsets, completed with what the log cannot
// observe:
//   gyroscope b      regressed as it is: absolute (scope kCalibrated);
//   accelerometer b  regressed; the drift is calibrated, its level (the
//                    mean over the log) is the reference's (kDrift);
//   k and alpha      the base model's polynomials with their covariance
//                    (kBaseModel), or the profile's nominal constants the fit
//                    held them at (kNominal: not calibrated).
// The model's method is kOffsets and ThermalModel::scope says the above per
// parameter; the coefficient covariance keeps the regression's offset blocks
// and the base model's scale and misalignment blocks (the two are
// independent data; no cross terms).
#pragma once

#include <string>
#include <vector>

#include "core/artifacts.h"

namespace chambercal {

// True for the fit.json of `fit --mode offsets`.
bool IsOffsetsFit(const FitArtifact& fit);

// Completes `model` (FitThermalModel of an offsets fit) as above. `base`: the
// base model the fit held k and alpha at (required when it did, refused when
// it did not); it must have the model's units and t_ref_c. Appends to
// `warnings` when the model's range lies outside the base model's. Throws
// chambercal::Error (kUsage) on a missing or mismatched base model.
void CompleteOffsetsModel(const FitArtifact& fit, const ThermalModel* base, ThermalModel* model,
                          std::vector<std::string>* warnings);

}  // namespace chambercal
