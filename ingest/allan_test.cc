#include "ingest/allan.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "tests/stat_util.h"

namespace chambercal::ingest {
namespace {

TEST(Allan, ClusterSizesAreLogSpacedAndBounded) {
  AllanOptions o;
  const auto m = AllanClusterSizes(100000, o);
  ASSERT_FALSE(m.empty());
  EXPECT_EQ(m.front(), 1);
  for (size_t i = 1; i < m.size(); ++i) EXPECT_GT(m[i], m[i - 1]);
  EXPECT_LE(m.back(), 25000);
  EXPECT_GT(m.back(), 25000 / 1.4);  // within one log step of the limit (10^(1/8) = 1.33)
  EXPECT_TRUE(AllanClusterSizes(10, o).empty());
}

// A linear rate ramp y = a t: consecutive cluster means differ by a tau, so
// AVAR = (a tau)^2 / 2 exactly for every cluster size.
TEST(Allan, RampGivesExactAllanDeviation) {
  const double rate = 10, a = 0.3;
  std::vector<double> y(5000);
  for (size_t i = 0; i < y.size(); ++i) y[i] = 7 + a * static_cast<double>(i) / rate;
  const auto m = AllanClusterSizes(y.size(), AllanOptions{});
  const auto adev = OverlappingAllanDeviation(y.data(), y.size(), rate, m);
  ASSERT_EQ(adev.size(), m.size());
  for (size_t j = 0; j < m.size(); ++j) {
    const double tau = static_cast<double>(m[j]) / rate;
    // Rounding of the cumulative sums (|S| ~ n^2 a / rate ~ 1e6) limits the
    // agreement to ~1e-9 relative.
    EXPECT_NEAR(adev[j], a * tau / std::sqrt(2.0), 1e-8 * a * tau) << tau;
  }
}

// The deviation of each cluster size does not depend on the sizes computed
// beside it (they are summed several at a time): the same bits as alone, for
// every number of sizes, and the direct sum over the terms.
TEST(Allan, EachClusterSizeAsAlone) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> normal(0, 1);
  const size_t n = 1001;  // odd: every size leaves a tail of terms
  std::vector<double> y(n);
  for (double& v : y) v = 3 + normal(rng);
  const auto m = AllanClusterSizes(n, AllanOptions{});
  ASSERT_GT(m.size(), 9u);
  const auto all = OverlappingAllanDeviation(y.data(), n, 1, m);
  ASSERT_EQ(all.size(), m.size());
  for (size_t count = 1; count <= m.size(); ++count) {
    const std::vector<long long> first(m.begin(), m.begin() + static_cast<long>(count));
    const auto part = OverlappingAllanDeviation(y.data(), n, 1, first);
    ASSERT_EQ(part.size(), count);
    for (size_t j = 0; j < count; ++j) EXPECT_EQ(part[j], all[j]) << count << " sizes, m " << m[j];
  }
  // Against the definition, summed directly.
  double mean = 0;
  for (double v : y) mean += v;
  mean /= static_cast<double>(n);
  std::vector<double> s(n + 1, 0);
  for (size_t i = 0; i < n; ++i) s[i + 1] = s[i] + (y[i] - mean);
  for (size_t j = 0; j < m.size(); ++j) {
    const auto mu = static_cast<size_t>(m[j]);
    const size_t terms = n + 1 - 2 * mu;
    double sum = 0;
    for (size_t k = 0; k < terms; ++k) {
      const double d = s[k + 2 * mu] - 2 * s[k + mu] + s[k];
      sum += d * d;
    }
    const double md = static_cast<double>(mu);
    EXPECT_NEAR(all[j], std::sqrt(sum / (2 * md * md * static_cast<double>(terms))),
                1e-12 * all[j]);
  }
}

// Bounds on the overlapping Allan deviation of white noise, in units of its
// expectation N / sqrt(tau), each exceeded with probability <= tail. With m
// samples per cluster the T = n + 1 - 2m terms are d_k = (sum of the m
// samples after k + m) - (sum of the m from k), so sum d_k^2 / sigma^2 =
// z^T W^T W z for iid N(0, 1) z: a Gaussian quadratic form with mean tr =
// 2 m T, whose eigenvalues a_i >= 0 have sum a_i^2 = sum_l (T - |l|) r(l)^2
// and max a_i <= sum_l |r(l)| (Gershgorin), r(l) = 2m - 3|l| (|l| <= m),
// |l| - 2m (m <= |l| < 2m) the kernel's autocorrelation. Laurent & Massart
// (2000, Lemma 1): P(Q - tr >= 2 |a|_2 sqrt(x) + 2 |a|_inf x) <= e^-x and
// P(tr - Q >= 2 |a|_2 sqrt(x)) <= e^-x. ADEV^2 / (N^2 / tau) = Q / tr.
std::pair<double, double> WhiteAdevRatioBounds(size_t n, long long m, double tail) {
  const double md = static_cast<double>(m);
  const double terms = static_cast<double>(n) + 1 - 2 * md;
  double sum_a2 = 0, max_a = 0;
  for (long long l = 0; l < 2 * m; ++l) {
    const double ld = static_cast<double>(l);
    const double r = l <= m ? 2 * md - 3 * ld : ld - 2 * md;
    const double copies = l == 0 ? 1 : 2;
    sum_a2 += copies * std::max(terms - ld, 0.0) * r * r;
    max_a += copies * std::abs(r);
  }
  const double tr = 2 * md * terms, x = -std::log(tail);
  const double lo = std::max(tr - 2 * std::sqrt(sum_a2 * x), 0.0);
  const double hi = tr + 2 * std::sqrt(sum_a2 * x) + 2 * max_a * x;
  return {std::sqrt(lo / tr), std::sqrt(hi / tr)};
}

// White noise of standard deviation sigma at rate f: density N = sigma /
// sqrt(f) and ADEV(tau) = N / sqrt(tau). Each ADEV point is checked against
// WhiteAdevRatioBounds, the false-failure budget 1e-4 split evenly over the
// 2 tails of the 3 axes x all taus. The density is a weighted mean of log
// (ADEV sqrt(tau)) over the white region, so it lies inside the envelope of
// those bounds whenever the points pass: no extra probability, and a weak
// check (the points carry the power: at tau = 1 s the bounds are about
// +-8 %).
TEST(Allan, RecoversWhiteNoiseDensity) {
  const double rate = 100, sigma = 2.0;
  const size_t n = 200000;
  std::mt19937_64 rng(chambercal::testing::TestSeed(5));
  std::normal_distribution<double> normal(0, sigma);
  std::array<std::vector<double>, 3> y;
  for (auto& axis : y) {
    axis.resize(n);
    for (double& v : axis) v = 1000 + normal(rng);
  }
  const AllanCurve c = ComputeAllanCurve<double>({y[0].data(), y[1].data(), y[2].data()}, n, rate);
  const double density = sigma / std::sqrt(rate);
  ASSERT_FALSE(c.tau_s.empty());
  const double tail = 1e-4 / (2 * 3 * static_cast<double>(c.tau_s.size()));
  for (int axis = 0; axis < 3; ++axis) {
    double envelope_lo = 1e300, envelope_hi = 0;
    for (size_t j = 0; j < c.tau_s.size(); ++j) {
      const auto m = std::llround(c.tau_s[j] * rate);
      const auto [lo, hi] = WhiteAdevRatioBounds(n, m, tail);
      envelope_lo = std::min(envelope_lo, lo);
      envelope_hi = std::max(envelope_hi, hi);
      const double ratio = c.adev[axis][j] / (density / std::sqrt(c.tau_s[j]));
      EXPECT_GT(ratio, lo) << "axis " << axis << " tau " << c.tau_s[j];
      EXPECT_LT(ratio, hi) << "axis " << axis << " tau " << c.tau_s[j];
    }
    EXPECT_GT(c.white_noise_density[axis] / density, envelope_lo) << axis;
    EXPECT_LT(c.white_noise_density[axis] / density, envelope_hi) << axis;
    EXPECT_DOUBLE_EQ(c.bias_instability[axis],
                     *std::min_element(c.adev[axis].begin(), c.adev[axis].end()) / 0.664);
  }
}

// Float input (as the ingest buffers keep it) gives the same curve to float
// precision.
TEST(Allan, FloatAndDoubleAgree) {
  const size_t n = 20000;
  std::mt19937_64 rng(9);
  std::normal_distribution<double> normal(0, 3);
  std::array<std::vector<double>, 3> d;
  std::array<std::vector<float>, 3> f;
  for (int a = 0; a < 3; ++a) {
    for (size_t i = 0; i < n; ++i) {
      d[a].push_back(std::round(normal(rng)));  // integer counts: exact in float
      f[a].push_back(static_cast<float>(d[a].back()));
    }
  }
  const AllanCurve cd = ComputeAllanCurve<double>({d[0].data(), d[1].data(), d[2].data()}, n, 50);
  const AllanCurve cf = ComputeAllanCurve<float>({f[0].data(), f[1].data(), f[2].data()}, n, 50);
  ASSERT_EQ(cd.tau_s, cf.tau_s);
  for (int a = 0; a < 3; ++a) EXPECT_EQ(cd.adev[a], cf.adev[a]);
  // The same samples interleaved (x y z x y z ..., as ingest keeps them):
  // the same curve, bit for bit.
  std::vector<float> xyz;
  for (size_t i = 0; i < n; ++i) {
    for (int a = 0; a < 3; ++a) xyz.push_back(f[a][i]);
  }
  const AllanCurve ci =
      ComputeAllanCurve<float>({xyz.data(), xyz.data() + 1, xyz.data() + 2}, n, 50, {}, 3);
  ASSERT_EQ(ci.tau_s, cf.tau_s);
  for (int a = 0; a < 3; ++a) {
    EXPECT_EQ(ci.adev[a], cf.adev[a]);
    EXPECT_EQ(ci.white_noise_density[a], cf.white_noise_density[a]);
  }
}

TEST(Allan, FallsBackToTauOneSecondWithoutWhiteRegion) {
  // A ramp has slope +1 everywhere: no white region; the density is then
  // read at tau = 1 s (interpolated in log-log).
  const double rate = 10;
  std::vector<double> y(4000);
  for (size_t i = 0; i < y.size(); ++i) y[i] = static_cast<double>(i) / rate;
  const AllanCurve c = ComputeAllanCurve<double>({y.data(), y.data(), y.data()}, y.size(), rate);
  EXPECT_NEAR(c.white_noise_density[0], 1.0 / std::sqrt(2.0), 1e-6);
}

}  // namespace
}  // namespace chambercal::ingest
