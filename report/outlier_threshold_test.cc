#include "report/outlier_threshold.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "datasets/random.h"
#include "report/fleet.h"
#include "tests/stat_util.h"

namespace chambercal::report {
namespace {

using chambercal::testing::BinomialPmf;
using chambercal::testing::BinomialUpperTail;
using chambercal::testing::NormalUpperQuantile;
using chambercal::testing::TestSeed;

// One metric of n iid N(0, 1) values, scored as the only metric of its page.
FleetMetric CleanMetric(SimRng* rng, int n, const FleetOptions& o) {
  FleetMetric m;
  for (int i = 0; i < n; ++i) m.values.push_back(rng->Normal());
  ComputeFleetStatistics(o, 1, &m);
  return m;
}

TEST(RobustZThreshold, MedianInPlace) {
  std::vector<double> odd = {5, 1, 3}, even = {4, 1, 3, 2}, none;
  EXPECT_EQ(MedianInPlace(&odd), 3);
  EXPECT_EQ(MedianInPlace(&even), 2.5);
  EXPECT_TRUE(std::isnan(MedianInPlace(&none)));
}

// The rate at which clean metrics of 12 units flag some unit at q = 0.01:
// K = 20000 metrics, C of them flagged, C ~ Binomial(K, p) with p = P(T_12 >
// threshold). p <= 0.01 but for the Monte-Carlo's 1e-6 (outlier_threshold.h).
// p >= 0.003 but for P(Binomial(20000, 0.003) >= 125) (the threshold is the
// 125th largest of 20000 draws; computed below, < 1e-10). The test fails
// for a correct implementation with probability <= 1e-5 + 1e-5 + 1e-6 + 1e-10.
TEST(RobustZThreshold, CleanMetricsFlagAtTheStatedRate) {
  constexpr int kMetrics = 20000, kUnits = 12;
  FleetOptions o;
  o.outlier_alpha = 0.01;
  ASSERT_LT(BinomialUpperTail(kMetrics, 0.003, 125), 1e-10);
  // hi: P(C >= hi) <= 1e-5 at p = 0.01; lo: P(C <= lo) <= 1e-5 at p = 0.003.
  int hi = 0, lo = -1;
  for (double below = 0; 1 - below > 1e-5; ++hi) below += BinomialPmf(kMetrics, 0.01, hi);
  for (double tail = 0; (tail += BinomialPmf(kMetrics, 0.003, lo + 1)) <= 1e-5;) ++lo;
  SimRng rng(TestSeed(2024));
  int flagged = 0;
  for (int k = 0; k < kMetrics; ++k)
    flagged += CleanMetric(&rng, kUnits, o).outliers.empty() ? 0 : 1;
  EXPECT_LT(flagged, hi) << "bounds (" << lo << ", " << hi << ")";
  EXPECT_GT(flagged, lo) << "bounds (" << lo << ", " << hi << ")";
  RecordProperty("flagged", flagged);  // 127 of 20000 with the fixed seed
}

// Clean fleets of 12 and 30 units at α = 4e-5 (one metric each): each gets a
// flag with probability <= 4e-5 + 1e-6, the test fails with <= 8.2e-5.
TEST(RobustZThreshold, CleanFleetsGetNoFlag) {
  FleetOptions o;
  o.outlier_alpha = 4e-5;
  SimRng rng(TestSeed(77));
  for (int n : {12, 30}) {
    const FleetMetric m = CleanMetric(&rng, n, o);
    EXPECT_TRUE(m.outliers_evaluated);
    EXPECT_TRUE(m.outliers.empty()) << n << " units, z* = " << m.z_threshold;
  }
}

// n - 1 clean values at the normal quantiles Φ⁻¹((i - 0.5) / (n - 1)) (a
// typical clean sample, deterministic) and one at `sigmas`.
std::vector<double> TypicalWithOutlier(int n, double sigmas) {
  std::vector<double> v;
  for (int i = 1; i < n; ++i) {
    const double p = (i - 0.5) / (n - 1);
    v.push_back(p < 0.5 ? -NormalUpperQuantile(p) : NormalUpperQuantile(1 - p));
  }
  v.push_back(sigmas);
  return v;
}

// At the page defaults (α = 0.01 over the 52 metrics of a page with fits) a
// unit 10σ off is flagged among 30 units; among 12 and 8 the threshold z*(n)
// is above 10 (the heavy tail of a small fleet's robust z, fleet.h) and it
// takes 20σ (z = 18.0 > z*(12) = 14.4) and 40σ (z = 34 > z*(8) = 26.7). Deterministic: the typical
// clean sample above.
TEST(RobustZThreshold, GrossOutliersAreFlagged) {
  const FleetOptions o;
  struct Case {
    int n;
    double flagged_sigmas, unflagged_sigmas;
  };
  for (const Case& c : {Case{30, 10, 0}, Case{12, 20, 10}, Case{8, 40, 10}}) {
    SCOPED_TRACE(c.n);
    FleetMetric m;
    m.values = TypicalWithOutlier(c.n, c.flagged_sigmas);
    ComputeFleetStatistics(o, 52, &m);
    EXPECT_EQ(m.outliers, std::vector<int>{c.n - 1}) << "z* = " << m.z_threshold;
    if (c.unflagged_sigmas > 0) {
      m.values = TypicalWithOutlier(c.n, c.unflagged_sigmas);
      ComputeFleetStatistics(o, 52, &m);
      EXPECT_TRUE(m.outliers.empty());
    }
  }
}

TEST(RobustZThreshold, IsCachedAndRejectsBadLevels) {
  EXPECT_EQ(RobustZThreshold(12, 0.01), RobustZThreshold(12, 0.01));
  EXPECT_GT(RobustZThreshold(12, 0.001), RobustZThreshold(12, 0.01));
  EXPECT_GT(RobustZThreshold(8, 0.01), RobustZThreshold(12, 0.01));
  EXPECT_TRUE(std::isinf(RobustZThreshold(2, 0.01)));
  EXPECT_THROW(RobustZThreshold(12, 0), Error);
  EXPECT_THROW(RobustZThreshold(12, 0.6), Error);
  EXPECT_THROW(RobustZThreshold(1000, 1e-7), Error);
}

}  // namespace
}  // namespace chambercal::report
