#include "report/outlier_threshold.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <mutex>
#include <optional>
#include <queue>
#include <string>
#include <utility>

#include "core/error.h"
#include "datasets/random.h"
#include "report/text.h"

namespace chambercal::report {
namespace {

constexpr double kExpectedAbove = 200;          // μ = qN, draws expected above t(n, q)
constexpr double kMonteCarloFailure = 1e-6;     // P(threshold below t(n, q)), over seeds
constexpr double kMaxWork = 1e9;                // n N, normal deviates per threshold
constexpr uint64_t kSeed = 0x6f75746c69657273;  // fixed: the threshold is reproducible

// T_n = max_i 0.6745 |x_i − median| / MAD of the values *x (reordered), or
// nothing when T_n <= `floor` (then the MAD is not needed: T_n > floor
// needs MAD < d = 0.6745 max|x_i − median| / floor, so at least ⌈n/2⌉
// deviations below d, a count instead of a second selection). The largest
// deviation is that of the minimum or maximum.
std::optional<double> MaxRobustZAbove(double floor, std::vector<double>* x) {
  const auto [lo, hi] = std::minmax_element(x->begin(), x->end());
  const double min = *lo, max = *hi;
  const double median = MedianInPlace(x);
  const double max_dev = std::max(max - median, median - min);
  const double d = floor > 0 ? 0.6745 * max_dev / floor : INFINITY;
  size_t below = 0;
  for (double& v : *x) {
    v = std::fabs(v - median);
    below += v < d ? 1 : 0;
  }
  // The MAD is the ⌈n/2⌉-th smallest deviation (odd n) or at least the
  // (n/2)-th (even n).
  if (below < (x->size() + 1) / 2) return std::nullopt;
  return 0.6745 * max_dev / MedianInPlace(x);
}

double MonteCarloThreshold(int n, double q) {
  const auto draws = static_cast<size_t>(std::ceil(kExpectedAbove / q));
  const double mu = q * static_cast<double>(draws);
  const auto r =
      static_cast<size_t>(std::floor(mu - std::sqrt(2 * mu * std::log(1 / kMonteCarloFailure))));
  SimRng rng(kSeed, static_cast<uint64_t>(n));
  std::vector<double> x(static_cast<size_t>(n));
  // The r largest draws so far (r >= 1 since μ >= 200); a draw below the
  // smallest of them cannot be among the r largest of all.
  std::priority_queue<double, std::vector<double>, std::greater<>> top;
  for (size_t k = 0; k < draws; ++k) {
    for (double& v : x) v = rng.Normal();
    const double floor = top.size() < r ? 0.0 : top.top();
    const std::optional<double> t = MaxRobustZAbove(floor, &x);
    if (!t) continue;
    top.push(*t);
    if (top.size() > r) top.pop();
  }
  return top.top();  // the r-th largest
}

}  // namespace

double MedianInPlace(std::vector<double>* v) {
  if (v->empty()) return NAN;
  const size_t h = v->size() / 2;
  std::nth_element(v->begin(), v->begin() + static_cast<long>(h), v->end());
  const double upper = (*v)[h];
  if (v->size() % 2) return upper;
  return 0.5 * (*std::max_element(v->begin(), v->begin() + static_cast<long>(h)) + upper);
}

double RobustZThreshold(int n, double q) {
  if (!(q > 0 && q <= 0.5)) {
    throw Error(ErrorKind::kUsage,
                "false-flag probability per metric " + FormatCompact(q) + " is not in (0, 0.5]");
  }
  if (n <= 2) return INFINITY;
  if (n * kExpectedAbove / q > kMaxWork) {
    throw Error(ErrorKind::kUsage,
                "the outlier threshold for " + std::to_string(n) + " units at " + FormatCompact(q) +
                    " per metric needs too many Monte-Carlo draws (" +
                    FormatCompact(n * kExpectedAbove / q) + " normal deviates, at most " +
                    FormatCompact(kMaxWork) + ")",
                "raise the fleet's outlier alpha or set a fixed --outlier-z");
  }
  static std::mutex mutex;
  static std::map<std::pair<int, double>, double> cache;
  std::lock_guard<std::mutex> lock(mutex);
  const auto key = std::make_pair(n, q);
  auto it = cache.find(key);
  if (it == cache.end()) it = cache.emplace(key, MonteCarloThreshold(n, q)).first;
  return it->second;
}

}  // namespace chambercal::report
