// Overlapping Allan deviation and the noise terms read off it (IEEE Std
// 952-1997, annex C; El-Sheimy et al. 2008).
//
// For samples y_i (i = 0..N-1) at period tau0 and a cluster of m samples,
// tau = m tau0, with the integral X_k = tau0 * sum_{i<k} y_i:
//
//   AVAR(tau) = 1 / (2 tau^2 (N - 2m)) * sum_{k=0}^{N-2m-1} (X_{k+2m} - 2 X_{k+m} + X_k)^2
//
// which is O(N) per tau from the cumulative sums. Cluster sizes are log-spaced.
#pragma once

#include <array>
#include <cstddef>
#include <vector>

#include "core/artifacts.h"

namespace chambercal::ingest {

struct AllanOptions {
  // Cluster sizes m per decade of tau (log-spaced, rounded, distinct).
  int points_per_decade = 8;
  // Largest cluster as a fraction of the record: m <= max_cluster_fraction * N,
  // which leaves at least (1 - 2 * fraction) N terms in the largest-tau sum.
  double max_cluster_fraction = 0.25;
  // A tau point belongs to the white-noise region when the log-log slopes of
  // its adjacent curve segments average within this of -1/2, and it lies at
  // or below the tau of the curve minimum.
  double white_slope_tolerance = 0.2;
  // Records shorter than this give no curve [samples].
  size_t min_samples = 64;
};

// Cluster sizes used for a record of n samples.
std::vector<long long> AllanClusterSizes(size_t n, const AllanOptions& options);

// Overlapping Allan deviation of one axis for the given cluster sizes, in the
// units of y. Requires 2 * max(m) < n.
std::vector<double> OverlappingAllanDeviation(const double* y, size_t n, double rate_hz,
                                              const std::vector<long long>& m);

// White-noise density [units/sqrt(Hz)] from a curve: the -1/2 line
// ADEV = N / sqrt(tau) fitted in log-log (slope fixed) over the white-noise
// region, each point weighted by its number of clusters (N - 2m)/m (the
// inverse variance of log ADEV for white noise); when no point qualifies, the
// curve's value at tau = 1 s (log-log interpolation) or, outside the tau
// range, adev(tau0) * sqrt(tau0).
double WhiteNoiseDensity(const std::vector<double>& tau_s, const std::vector<double>& adev,
                         const std::vector<long long>& m, size_t n, const AllanOptions& options);

// Bias instability [units]: min ADEV / 0.664 (the flicker floor
// sqrt(2 ln2 / pi) B). For a record too short to reach the floor this is an
// upper bound.
double BiasInstability(const std::vector<double>& adev);

// The full curve of three axes sampled together (sample i of axis k at
// `axis[k][i * stride]`, any offset removed by the caller is irrelevant to
// ADEV). Empty curve (no taus) when n < options.min_samples.
template <typename T>
AllanCurve ComputeAllanCurve(const std::array<const T*, 3>& axis, size_t n, double rate_hz,
                             const AllanOptions& options = {}, size_t stride = 1);

extern template AllanCurve ComputeAllanCurve<float>(const std::array<const float*, 3>&, size_t,
                                                    double, const AllanOptions&, size_t);
extern template AllanCurve ComputeAllanCurve<double>(const std::array<const double*, 3>&, size_t,
                                                     double, const AllanOptions&, size_t);

}  // namespace chambercal::ingest
