// The artifacts of core/artifacts.h as Python objects: dicts of plain values
// and numpy arrays, read by the C++ readers (ReadPlateaus, ReadFit,
// ReadModel), so Python sees exactly what the stages see.
//
// Per-pose and per-residual records become columns (one numpy array per
// field, one row per pose), so that a plateau's means are one (N, 3) array.
// Vectors are float64 arrays of shape (3,), matrices (3, 3) or (12, 12);
// parameters are indexed by the names of chambercal.PARAM_NAMES (eq. 5 order).
#pragma once

#include <pybind11/pybind11.h>

#include "core/artifacts.h"

namespace chambercal::python {

pybind11::dict PlateausDict(const PlateausArtifact& a);
pybind11::dict FitDict(const FitArtifact& a);
pybind11::dict ModelDict(const ThermalModel& m);

}  // namespace chambercal::python
