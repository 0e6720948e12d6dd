// Distribution quantiles and seeds for the statistical tests.
//
// Every Monte-Carlo or spread test in the suite takes its bounds from these
// quantiles so that a correct implementation fails with a stated probability
// (<= 1e-4 per test), for any seed. CHAMBERCAL_TEST_SEED=<n> replaces each
// test's fixed seed by one derived from n (tests/seed_check.sh runs the
// statistical tests over many such seeds); unset, the fixed seeds keep the
// suite reproducible.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <algorithm>
#include <string>

#include "core/statistics.h"

namespace chambercal::testing {

// The fixed seed `fixed`, or, when CHAMBERCAL_TEST_SEED is set, a seed mixed
// from it and `fixed` (SplitMix64), so that the tests of one run still draw
// different streams.
inline uint64_t TestSeed(uint64_t fixed) {
  const char* env = std::getenv("CHAMBERCAL_TEST_SEED");
  if (env == nullptr || *env == '\0') return fixed;
  uint64_t z = std::strtoull(env, nullptr, 10) * 0x9E3779B97F4A7C15ull + fixed;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// x with P(chi2_dof <= x) = p (lower) or P(chi2_dof > x) = p (upper), by
// bisection on the regularised incomplete gamma functions of
// core/statistics.h (tested against closed forms in fit/consistency_test.cc):
// accurate to ~1e-12 relative.
inline double ChiSquareLowerQuantile(double p, double dof) {
  double lo = 0, hi = dof + 100 * std::sqrt(2 * dof) + 100;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    (RegularizedGammaP(dof / 2, mid / 2) < p ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}
inline double ChiSquareUpperQuantile(double p, double dof) {
  double lo = 0, hi = dof + 100 * std::sqrt(2 * dof) + 100;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    (RegularizedGammaQ(dof / 2, mid / 2) > p ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

// z with P(N(0,1) > z) = p, for p in (0, 0.5]: bisection on erfc.
inline double NormalUpperQuantile(double p) {
  double lo = 0, hi = 40;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    (0.5 * std::erfc(mid / std::sqrt(2.0)) > p ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

// P(X >= k) and P(X <= k) for X ~ Binomial(n, q), summed exactly in logs.
inline double BinomialPmf(int n, double q, int i) {
  return std::exp(std::lgamma(n + 1.0) - std::lgamma(i + 1.0) - std::lgamma(n - i + 1.0) +
                  i * std::log(q) + (n - i) * std::log1p(-q));
}
inline double BinomialUpperTail(int n, double q, int k) {
  double sum = 0;
  for (int i = std::max(k, 0); i <= n; ++i) sum += BinomialPmf(n, q, i);
  return sum;
}
inline double BinomialLowerTail(int n, double q, int k) {
  double sum = 0;
  for (int i = 0; i <= std::min(k, n); ++i) sum += BinomialPmf(n, q, i);
  return sum;
}

}  // namespace chambercal::testing
