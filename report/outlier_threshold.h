// The threshold on the robust z-score of the fleet summary, from the null
// distribution of the score for n clean units.
//
// For n iid normal values x_i (any mean and σ: the score does not depend on
// them) the robust z is z_i = 0.6745 (x_i − median) / MAD. Its tail is
// heavier than the normal one (the MAD of n values is itself noisy), so one
// fixed threshold gives a false-flag rate that depends on n. Instead the
// threshold of a metric with n units is the (1 − q) quantile t(n, q) of
// T_n = max_i |z_i|: a metric of n clean units flags some unit with
// probability q. With q = α / m for the m metrics of a page (union bound,
// whatever their correlation) a fleet of clean units gets any flag with
// probability ≤ α.
#pragma once

#include <vector>

namespace chambercal::report {

// Median of *v (reordered; NaN when empty): the middle value, or the mean of
// the two middle values for an even count.
double MedianInPlace(std::vector<double>* v);

// An upper bound on t(n, q), from a deterministic Monte-Carlo of T_n: N =
// ⌈200 / q⌉ draws of n standard normal values (datasets/random.h, a fixed
// seed per n), threshold = the r-th largest draw with r = ⌊μ − √(2μ ln 10⁶)⌋,
// μ = qN (≈ 125 of the ≈ 200 draws expected above t(n, q)). The number of
// draws at or above t(n, q) is Binomial(N, q); it falls below r with
// probability ≤ exp(−(μ − r)² / 2μ) ≤ 1e-6 (Chernoff), so the threshold
// lies below t(n, q) for at most one seed in 10⁶: P(T_n > threshold) ≤ q
// but for that chance. It is not much above t(n, q) either: the r-th largest
// is near the (1 − 0.63 q) quantile (20000 clean metrics of 12 units at
// q = 0.01 flagged 127 times, see the test). Cost: 200 n / q normal
// deviates (n = 100 at α = 0.01 over 52 metrics: 10⁸),
// cached per (n, q) for the process. n ≤ 2: +∞ (|z| = 0.6745 for both of
// two units, 0 for one: nothing stands out). Throws chambercal::Error
// (kUsage) for q outside (0, 0.5] or 200 n / q above 10⁹ (at α = 0.01 over
// 52 metrics: fleets above 961 units; raise α or set a fixed threshold).
double RobustZThreshold(int n, double q);

}  // namespace chambercal::report
