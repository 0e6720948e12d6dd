#include "ingest/allan.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "ingest/large_buffer.h"

namespace chambercal::ingest {

std::vector<long long> AllanClusterSizes(size_t n, const AllanOptions& options) {
  std::vector<long long> m;
  if (n < options.min_samples || n < 4) return m;
  const double max_m = std::floor(options.max_cluster_fraction * static_cast<double>(n));
  const long long limit =
      std::min<long long>(static_cast<long long>(max_m), static_cast<long long>((n - 1) / 2));
  const int ppd = std::max(1, options.points_per_decade);
  for (int j = 0;; ++j) {
    const long long v = std::llround(std::pow(10.0, static_cast<double>(j) / ppd));
    if (v > limit) break;
    if (m.empty() || v > m.back()) m.push_back(v);
  }
  return m;
}

namespace {

// Four doubles (two registers without AVX): in AdevFromSums, lane j sums
// the terms k = j mod 4.
typedef double V4 __attribute__((vector_size(32)));
inline void Load(V4* v, const double* p) { std::memcpy(v, p, sizeof *v); }

// ADEV for each cluster size from the prefix sums S_k = sum_{i<k} (y_i - mean),
// k = 0..n; the tau0 factors cancel:
//   AVAR(m) = sum_k (S_{k+2m} - 2 S_{k+m} + S_k)^2 / (2 m^2 (N + 1 - 2m)).
// Four partial sums in a fixed order: vectorisable and deterministic.
//
// Four cluster sizes at a time, sharing the loads of S_k: each size's sums
// are a chain of additions, each waiting for the one before, and one size
// alone ran at the latency of an addition. Every size's four sums take their
// terms in the same order as alone, so the result is the same.
//
// A copy for AVX2 CPUs (the four sums in the lanes of one register, in the
// same order: without FMA no operation is contracted, so both copies give the
// same bits).
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx2", "default")))
#endif
std::vector<double>
AdevFromSums(const double* s, size_t n, const std::vector<long long>& m) {
  constexpr size_t kGroup = 4;
  size_t count = 0;  // cluster sizes with terms (2 m < n)
  while (count < m.size() && 2 * static_cast<size_t>(m[count]) < n) ++count;
  std::vector<double> out(count);
  for (size_t g = 0; g < count; g += kGroup) {
    const size_t sizes = std::min(kGroup, count - g);
    size_t mu[kGroup], terms[kGroup];
    V4 acc[kGroup];
    for (size_t i = 0; i < kGroup; ++i) {
      // Unused slots repeat the group's last size (summed, not stored).
      mu[i] = static_cast<size_t>(m[g + std::min(i, sizes - 1)]);
      terms[i] = n + 1 - 2 * mu[i];  // k = 0 .. N - 2m
      acc[i] = V4{0, 0, 0, 0};
    }
    // The sizes ascend, so the last has the fewest terms: all sizes together
    // up to its last group of four, then each alone.
    size_t k = 0;
    for (; k + 4 <= terms[kGroup - 1]; k += 4) {
      V4 a, b, c;
      Load(&a, s + k);
      for (size_t i = 0; i < kGroup; ++i) {
        Load(&b, s + k + mu[i]);
        Load(&c, s + k + 2 * mu[i]);
        const V4 d = c - 2 * b + a;
        acc[i] += d * d;
      }
    }
    for (size_t i = 0; i < sizes; ++i) {
      size_t j = k;
      for (; j + 4 <= terms[i]; j += 4) {
        V4 a, b, c;
        Load(&a, s + j);
        Load(&b, s + j + mu[i]);
        Load(&c, s + j + 2 * mu[i]);
        const V4 d = c - 2 * b + a;
        acc[i] += d * d;
      }
      double lane[4];
      std::memcpy(lane, &acc[i], sizeof lane);
      for (; j < terms[i]; ++j) {
        const double d = s[j + 2 * mu[i]] - 2 * s[j + mu[i]] + s[j];
        lane[0] += d * d;
      }
      const double total = (lane[0] + lane[1]) + (lane[2] + lane[3]);
      const double md = static_cast<double>(mu[i]);
      out[g + i] = std::sqrt(total / (2 * md * md * static_cast<double>(terms[i])));
    }
  }
  return out;
}

// y[i * stride], i < n.
template <typename T>
void PrefixSums(const T* y, size_t n, size_t stride, double* s) {
  double mean = 0;
  for (size_t i = 0; i < n; ++i) mean += static_cast<double>(y[i * stride]);
  mean /= static_cast<double>(n);
  double acc = 0;
  s[0] = 0;
  for (size_t i = 0; i < n; ++i) {
    acc += static_cast<double>(y[i * stride]) - mean;
    s[i + 1] = acc;
  }
}

// Room for the n + 1 prefix sums of n samples: this thread's buffer, which
// grows as needed and is kept. Ingest computes a curve for every visit of a
// plateau, and a fresh 2 MiB mapping for each (to fault in, clear and unmap
// again) would stall its row loop.
double* PrefixSumStore(size_t n) {
  thread_local LargeBuffer store;
  const size_t bytes = (n + 1) * sizeof(double);
  if (store.bytes() < bytes) store = LargeBuffer(bytes);
  return static_cast<double*>(store.data());
}

}  // namespace

std::vector<double> OverlappingAllanDeviation(const double* y, size_t n, double rate_hz,
                                              const std::vector<long long>& m) {
  (void)rate_hz;  // ADEV in output units does not depend on tau0 once m is fixed
  if (n == 0) return {};
  double* s = PrefixSumStore(n);
  PrefixSums(y, n, 1, s);
  return AdevFromSums(s, n, m);
}

double WhiteNoiseDensity(const std::vector<double>& tau_s, const std::vector<double>& adev,
                         const std::vector<long long>& m, size_t n, const AllanOptions& options) {
  const size_t k = std::min(tau_s.size(), adev.size());
  if (k == 0) return 0;
  size_t i_min = 0;
  for (size_t i = 1; i < k; ++i) {
    if (adev[i] < adev[i_min]) i_min = i;
  }
  std::vector<double> slope(k > 1 ? k - 1 : 0);
  for (size_t i = 0; i + 1 < k; ++i) {
    slope[i] = (adev[i + 1] > 0 && adev[i] > 0)
                   ? std::log(adev[i + 1] / adev[i]) / std::log(tau_s[i + 1] / tau_s[i])
                   : 0;
  }
  double sum_w = 0, sum = 0;
  for (size_t i = 0; i <= i_min && k > 1; ++i) {
    double s;
    if (i == 0) {
      s = slope[0];
    } else if (i == k - 1) {
      s = slope[i - 1];
    } else {
      s = 0.5 * (slope[i - 1] + slope[i]);
    }
    if (std::abs(s + 0.5) > options.white_slope_tolerance || !(adev[i] > 0)) continue;
    const double md = static_cast<double>(m[i]);
    const double w = (static_cast<double>(n) - 2 * md) / md;
    sum_w += w;
    sum += w * (std::log(adev[i]) + 0.5 * std::log(tau_s[i]));
  }
  if (sum_w > 0) return std::exp(sum / sum_w);
  // Fallbacks: the curve at tau = 1 s, or its first point on the -1/2 line.
  if (tau_s.front() <= 1.0 && tau_s[k - 1] >= 1.0) {
    for (size_t i = 0; i + 1 < k; ++i) {
      if (tau_s[i] <= 1.0 && tau_s[i + 1] >= 1.0) {
        if (tau_s[i + 1] == tau_s[i]) return adev[i];
        const double f = std::log(1.0 / tau_s[i]) / std::log(tau_s[i + 1] / tau_s[i]);
        return std::exp((1 - f) * std::log(adev[i]) + f * std::log(adev[i + 1]));
      }
    }
    return adev[k - 1];
  }
  return adev[0] * std::sqrt(tau_s[0]);
}

double BiasInstability(const std::vector<double>& adev) {
  if (adev.empty()) return 0;
  // Flicker floor of ADEV: sqrt(2 ln 2 / pi) * B = 0.664 B.
  return *std::min_element(adev.begin(), adev.end()) / 0.664;
}

template <typename T>
AllanCurve ComputeAllanCurve(const std::array<const T*, 3>& axis, size_t n, double rate_hz,
                             const AllanOptions& options, size_t stride) {
  AllanCurve curve;
  const std::vector<long long> m = AllanClusterSizes(n, options);
  if (m.empty() || !(rate_hz > 0)) return curve;
  for (long long mm : m) curve.tau_s.push_back(static_cast<double>(mm) / rate_hz);
  double* s = PrefixSumStore(n);
  for (int a = 0; a < 3; ++a) {
    PrefixSums(axis[a], n, stride, s);
    curve.adev[a] = AdevFromSums(s, n, m);
    curve.white_noise_density[a] = WhiteNoiseDensity(curve.tau_s, curve.adev[a], m, n, options);
    curve.bias_instability[a] = BiasInstability(curve.adev[a]);
  }
  return curve;
}

template AllanCurve ComputeAllanCurve<float>(const std::array<const float*, 3>&, size_t, double,
                                             const AllanOptions&, size_t);
template AllanCurve ComputeAllanCurve<double>(const std::array<const double*, 3>&, size_t, double,
                                              const AllanOptions&, size_t);

}  // namespace chambercal::ingest
