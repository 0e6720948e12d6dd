// Segmentation of a log into temperature plateaus and static intervals.
//
// Everything here works on compact summaries that grow with the duration of
// the log at a bounded rate (and coarsen past a cap), never on the rows: the
// temperature trace is binned in time, the static detector keeps one
// (possibly merged) value per sample.
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "ingest/large_buffer.h"

namespace chambercal::ingest {

// ------------------------------------------------------------ temperature
// Sensor (and chamber) temperature averaged in time bins of bin_s. When more
// than max_bins bins exist, neighbouring bins merge pairwise and bin_s
// doubles, so memory stays bounded for any log length.
class TemperatureTrace {
 public:
  struct Bin {
    long long index = 0;  // floor((t - t0) / bin_s)
    long long n = 0;      // samples
    double t_sum = 0, temp_sum = 0;
    long long n_chamber = 0;
    double chamber_sum = 0;
    double temp_min = 0, temp_max = 0;
    double t() const { return t_sum / static_cast<double>(n); }
    double temp() const { return temp_sum / static_cast<double>(n); }
  };

  explicit TemperatureTrace(double bin_s = 1.0, size_t max_bins = size_t{1} << 19);
  // Inline: it runs for every row of a log. Most samples fall in the
  // current bin, whose time range is cached (empty before the first sample
  // and after a coarsening): one test before any division.
  void Add(double t, double temp_c) { AddSample(t, temp_c, nullptr); }
  // With the chamber's temperature of the same sample.
  void Add(double t, double temp_c, double chamber_c) { AddSample(t, temp_c, &chamber_c); }
  const std::vector<Bin>& bins() const { return bins_; }
  double bin_s() const { return bin_s_; }
  bool empty() const { return bins_.empty(); }

  // At most max_points evenly spaced (by bin) means of time and temperature
  // for plotting; chamber is filled when every output point has chamber
  // samples.
  void Decimate(size_t max_points, std::vector<double>* t_s, std::vector<double>* temp_c,
                std::vector<double>* chamber_c) const;

 private:
  // chamber_c: nullptr without one.
  [[gnu::always_inline]] void AddSample(double t, double temp_c, const double* chamber_c) {
    if (!(t >= cur_lo_ && t < cur_hi_)) {
      AddToNewBin(t, temp_c, chamber_c);
      return;
    }
    AddTo(bins_.back(), t, temp_c, chamber_c);
  }
  static void AddTo(Bin& b, double t, double temp_c, const double* chamber_c) {
    ++b.n;
    b.t_sum += t;
    b.temp_sum += temp_c;
    b.temp_min = std::min(b.temp_min, temp_c);
    b.temp_max = std::max(b.temp_max, temp_c);
    if (chamber_c != nullptr) {
      ++b.n_chamber;
      b.chamber_sum += *chamber_c;
    }
  }
  // AddSample outside the cached range: opens the bin of time t (unless it
  // is the last one), caches its range, adds the sample, and coarsens when
  // there are then more than max_bins_ bins.
  void AddToNewBin(double t, double temp_c, const double* chamber_c);
  void NewBin(double t, double temp_c);
  void Coarsen();
  double bin_s_;
  size_t max_bins_;
  bool have_t0_ = false;
  double t0_ = 0;
  double cur_lo_ = 0, cur_hi_ = 0;  // time range that surely maps to bins_.back()
  std::vector<Bin> bins_;
};

// ------------------------------------------------------------ plateaus
struct PlateauOptions {
  // The temperature is stable where |dT/dt| < max_rate_c_per_min [deg C/min],
  // dT/dt being the slope of a least-squares line through the trace over
  // slope_window_s centred on the point (robust to the quantisation and noise
  // of temp_c).
  double max_rate_c_per_min = 0.1;
  // A plateau is a stable stretch lasting at least min_duration_s [s].
  double min_duration_s = 120;
  // Width of the slope fit [s]. A slope needs data over at least half the
  // window.
  double slope_window_s = 120;
  // Neighbouring plateaus whose mean temperatures differ by less than
  // merge_tolerance_c [deg C], with the temperature in between staying within
  // that tolerance of them, are one plateau (a short disturbance).
  double merge_tolerance_c = 1.0;
  // The line fit needs half a window of settled data, so the stable core
  // ends early; a plateau extends from its core over neighbouring trace bins
  // whose temperature stays within edge_tolerance_c [deg C] of the core mean.
  double edge_tolerance_c = 0.25;
  // Continuous-ramp mode when > 0: no stability test; every pose run goes to
  // the equal-width temperature bin of this width [deg C] its mean falls in,
  // bins counted from ramp_origin_c, and consecutive runs in the same bin and
  // ramp direction form one plateau.
  double ramp_bin_c = 0;
  double ramp_origin_c = 0;
  // Ramp mode: a settled run also ends where its temperature leaves its bin
  // by more than a quarter of the bin width (so that temperature noise at
  // an edge does not flip it), and a new run of the same pose starts there.
  // A log held still in one orientation through the whole ramp (PX4's and
  // ArduPilot's thermal-calibration logs) is one run otherwise.
  bool ramp_split_runs = false;
};

struct PlateauSpan {
  double t_start_s = 0, t_end_s = 0;
  double temp_c = 0;  // trace mean over the span
};

// Slope dT/dt [deg C/s] of the trace at each bin (weighted line fit over the
// window); NaN where the window holds too little data.
std::vector<double> TraceSlopes(const TemperatureTrace& trace, double window_s);

// Stable plateaus of the trace, in time order.
std::vector<PlateauSpan> FindPlateaus(const TemperatureTrace& trace, const PlateauOptions& options);

// Index of the span containing t, or -1.
int FindSpan(const std::vector<PlateauSpan>& spans, double t);

// A settled run (pose run or static interval) as the ramp mode sees it.
struct RunSpan {
  double t_start_s = 0, t_end_s = 0;
  double temp_c = 0;
};

// Ramp mode: groups runs (time order) into plateaus; returns the plateau
// index of each run and fills *plateaus.
std::vector<int> GroupRampRuns(const std::vector<RunSpan>& runs, const TemperatureTrace& trace,
                               const PlateauOptions& options, std::vector<PlateauSpan>* plateaus);

// ------------------------------------------------------------ static intervals
struct StaticDetectorOptions {
  // Length of the centred moving-variance window [s].
  double window_s = 1.0;
  // A sample is static when the norm of the per-axis accelerometer variance
  // vector over its window is below threshold_factor x the noise floor; the
  // floor is the floor_quantile quantile of that quantity over the log (the
  // log must be static for a larger fraction of its time than the quantile).
  double threshold_factor = 4.0;
  double floor_quantile = 0.1;
  // Shortest static interval kept [s].
  double min_duration_s = 1.0;
  // Fixed threshold [output units^2] instead of the automatic one when > 0.
  double threshold = 0;
  // A static interval is one where the sensor does not turn: a rate-table
  // spin at constant rate is as steady as a rest, so the accelerometer alone
  // reads it as static. A quiet interval is kept only when its gyroscope
  // mean lies within max_turn_rate [gyroscope output units, per axis] of the
  // resting level around it (RestingIntervals). 0 on any axis: not checked.
  std::array<double, 3> max_turn_rate{0, 0, 0};
  // The resting level of an interval is looked for among this many intervals
  // on either side of it (time order).
  int turn_neighbours = 10;
  // Cap on stored detector values; past it, neighbours merge (max).
  size_t max_points = size_t{1} << 21;
};

struct StaticInterval {
  double t_start_s = 0, t_end_s = 0;
};

// Which of the quiet intervals (time order, their gyroscope means in output
// units) are at rest. The resting level around interval i is the mean of the
// largest group of intervals within `neighbours` of i whose gyroscope means
// all lie within max_rate of one of them (the gyroscope's offset, which
// drifts only slowly with temperature); interval i rests when its mean lies
// within max_rate of that level (per-axis scaled distance at most 1). Spins
// at one rate form a group too, so a plan must rest more often than it
// spins at any one rate near any interval. All true when max_rate is not
// positive on every axis.
std::vector<bool> RestingIntervals(const std::vector<std::array<double, 3>>& gyro_means,
                                   const std::array<double, 3>& max_rate, int neighbours);

// What StaticDetector::Finish found.
struct StaticDetection {
  std::vector<StaticInterval> intervals;  // at rest, time order
  double noise_floor = 0, threshold = 0;  // of the accelerometer metric
  int turning = 0;  // quiet intervals left out because the gyroscope turned
};

// Norm of the per-axis variance vector of the last `window` 3-vectors,
// sqrt(var_x^2 + var_y^2 + var_z^2) [units^2] (the imu_tk static detector's
// quantity), by running sums recomputed exactly once per window.
class MovingVariance {
 public:
  explicit MovingVariance(size_t window);
  // Forgets the window (a discontinuity).
  void Reset();
  // Adds a sample; returns the metric of the window ending at it, or -1 while
  // the window is filling.
  double Add(const double x[3]) {
    const double m2 = AddSquared(x);
    return m2 < 0 ? m2 : std::sqrt(m2);
  }
  // The same, squared (var_x^2 + var_y^2 + var_z^2), without the root.
  double AddSquared(const double x[3]);
  size_t window() const { return window_; }
  // Samples since the last Reset().
  size_t count() const { return count_; }

 private:
  void Recompute();
  size_t window_;
  std::vector<std::array<double, 3>> ring_;
  size_t count_ = 0, head_ = 0, since_recompute_ = 0;
  std::array<double, 3> ref_{}, sum_{}, sum2_{};
  double inv_w_ = 0, inv_w1_ = 0;
};

// The metric of MovingVariance (squared) for both triples of a row, the
// accelerometer (values 0..2) and the gyroscope (3..5), evaluated every
// `stride` samples instead of every sample: the window is the last `blocks`
// whole strides, blocks = max(2, round(window / stride)). Each sample adds
// its offsets from the first sample since the last Reset() and their squares
// to the sums of its stride (two additions per value); at the end of a
// stride those sums enter a ring of the window's strides, whose running
// totals are recomputed from the ring once per window, and the metric is
// computed. With SSE2 the six values fill three 128-bit registers.
class StridedMovingVariance6 {
 public:
  StridedMovingVariance6(size_t window, size_t stride);
  // Forgets the window (a discontinuity).
  void Reset() {
    count_ = 0;
    in_stride_ = 0;
    strides_ = 0;
    head_ = 0;
    part_ = {};
    part2_ = {};
  }
  // Adds a sample. True when it ends a stride and the window is full: then
  // m2[k] = var_x^2 + var_y^2 + var_z^2 of triple k over the window's
  // samples (the last window() ones).
  [[gnu::always_inline]] inline bool Add(const double x[6], double m2[2]);
  size_t stride() const { return stride_; }
  // Samples in a full window: blocks x stride.
  size_t window() const { return blocks_ * stride_; }
  // Samples since the last Reset().
  size_t count() const { return count_; }

 private:
  bool EndStride(double m2[2]);
  size_t stride_, blocks_;
  size_t count_ = 0, in_stride_ = 0, strides_ = 0, head_ = 0;
  // Offsets from ref_: this stride's sums and squares, then per stride in
  // the ring (12 values: 6 sums, 6 sums of squares), and the window's totals.
  std::array<double, 6> ref_{}, part_{}, part2_{};
  std::vector<std::array<double, 12>> ring_;
  std::array<double, 6> sum_{}, sum2_{};
  double inv_w_ = 0, inv_w1_ = 0;
};

// Inline: it runs for most rows of a log. With SSE2, axes x and y share
// 128-bit lanes and z takes the scalar lane: the same operations in the same
// order on each axis as the plain loops, so the same results.
inline double MovingVariance::AddSquared(const double x_in[3]) {
#if defined(__SSE2__)
  const __m128d x01 = _mm_loadu_pd(x_in), x2 = _mm_load_sd(x_in + 2);
  if (count_ == 0) {
    _mm_storeu_pd(ref_.data(), x01);
    _mm_store_sd(ref_.data() + 2, x2);
    sum_ = {0, 0, 0};
    sum2_ = {0, 0, 0};
    since_recompute_ = 0;
  }
  const __m128d r01 = _mm_loadu_pd(ref_.data()), r2 = _mm_load_sd(ref_.data() + 2);
  __m128d s01 = _mm_loadu_pd(sum_.data()), s2 = _mm_load_sd(sum_.data() + 2);
  __m128d q01 = _mm_loadu_pd(sum2_.data()), q2 = _mm_load_sd(sum2_.data() + 2);
  double* slot = ring_[head_].data();
  if (count_ >= window_) {
    const __m128d d01 = _mm_sub_pd(_mm_loadu_pd(slot), r01);
    const __m128d d2 = _mm_sub_sd(_mm_load_sd(slot + 2), r2);
    s01 = _mm_sub_pd(s01, d01);
    s2 = _mm_sub_sd(s2, d2);
    q01 = _mm_sub_pd(q01, _mm_mul_pd(d01, d01));
    q2 = _mm_sub_sd(q2, _mm_mul_sd(d2, d2));
  }
  _mm_storeu_pd(slot, x01);
  _mm_store_sd(slot + 2, x2);
  {
    const __m128d d01 = _mm_sub_pd(x01, r01), d2 = _mm_sub_sd(x2, r2);
    s01 = _mm_add_pd(s01, d01);
    s2 = _mm_add_sd(s2, d2);
    q01 = _mm_add_pd(q01, _mm_mul_pd(d01, d01));
    q2 = _mm_add_sd(q2, _mm_mul_sd(d2, d2));
  }
  _mm_storeu_pd(sum_.data(), s01);
  _mm_store_sd(sum_.data() + 2, s2);
  _mm_storeu_pd(sum2_.data(), q01);
  _mm_store_sd(sum2_.data() + 2, q2);
  head_ = head_ + 1 == window_ ? 0 : head_ + 1;
  ++count_;
  if (count_ < window_) return -1;
  // Exact sums once per window stop the rounding drift of the running sums.
  if (++since_recompute_ >= window_) {
    Recompute();
    s01 = _mm_loadu_pd(sum_.data());
    s2 = _mm_load_sd(sum_.data() + 2);
    q01 = _mm_loadu_pd(sum2_.data());
    q2 = _mm_load_sd(sum2_.data() + 2);
  }
  // var = max(0, (q - s * s / w) / (w - 1)); MAXPD(v, 0) is 0 for NaN, -0
  // and negative v, as std::max(0.0, v).
  const __m128d w = _mm_set1_pd(inv_w_), w1 = _mm_set1_pd(inv_w1_), zero = _mm_setzero_pd();
  const __m128d v01 =
      _mm_max_pd(_mm_mul_pd(_mm_sub_pd(q01, _mm_mul_pd(_mm_mul_pd(s01, s01), w)), w1), zero);
  const __m128d v2 =
      _mm_max_sd(_mm_mul_sd(_mm_sub_sd(q2, _mm_mul_sd(_mm_mul_sd(s2, s2), w)), w1), zero);
  const __m128d n01 = _mm_mul_pd(v01, v01);
  // (0 + v0^2) + v1^2 + v2^2 in this order; 0 + v0^2 is v0^2 (v0^2 >= +0).
  double norm2 = _mm_cvtsd_f64(_mm_add_sd(n01, _mm_unpackhi_pd(n01, n01)));
  norm2 += _mm_cvtsd_f64(_mm_mul_sd(v2, v2));
  return norm2;
#else
  // Locals: the stores below cannot alias the input or each other.
  const double x[3] = {x_in[0], x_in[1], x_in[2]};
  if (count_ == 0) {
    for (int a = 0; a < 3; ++a) ref_[a] = x[a];
    sum_ = {0, 0, 0};
    sum2_ = {0, 0, 0};
    since_recompute_ = 0;
  }
  const double ref[3] = {ref_[0], ref_[1], ref_[2]};
  double s[3] = {sum_[0], sum_[1], sum_[2]};
  double q[3] = {sum2_[0], sum2_[1], sum2_[2]};
  double* slot = ring_[head_].data();
  if (count_ >= window_) {
    for (int a = 0; a < 3; ++a) {
      const double d = slot[a] - ref[a];
      s[a] -= d;
      q[a] -= d * d;
    }
  }
  for (int a = 0; a < 3; ++a) {
    slot[a] = x[a];
    const double d = x[a] - ref[a];
    s[a] += d;
    q[a] += d * d;
  }
  for (int a = 0; a < 3; ++a) {
    sum_[a] = s[a];
    sum2_[a] = q[a];
  }
  head_ = head_ + 1 == window_ ? 0 : head_ + 1;
  ++count_;
  if (count_ < window_) return -1;
  // Exact sums once per window stop the rounding drift of the running sums.
  if (++since_recompute_ >= window_) {
    Recompute();
    for (int a = 0; a < 3; ++a) {
      s[a] = sum_[a];
      q[a] = sum2_[a];
    }
  }
  double norm2 = 0;
  for (int a = 0; a < 3; ++a) {
    const double var = std::max(0.0, (q[a] - s[a] * s[a] * inv_w_) * inv_w1_);
    norm2 += var * var;
  }
  return norm2;
#endif
}

inline bool StridedMovingVariance6::Add(const double x_in[6], double m2[2]) {
#if defined(__SSE2__)
  __m128d x[3];
  for (int i = 0; i < 3; ++i) x[i] = _mm_loadu_pd(x_in + 2 * i);
  if (count_ == 0) {
    for (int i = 0; i < 3; ++i) _mm_storeu_pd(ref_.data() + 2 * i, x[i]);
  }
  for (int i = 0; i < 3; ++i) {
    const __m128d d = _mm_sub_pd(x[i], _mm_loadu_pd(ref_.data() + 2 * i));
    _mm_storeu_pd(part_.data() + 2 * i, _mm_add_pd(_mm_loadu_pd(part_.data() + 2 * i), d));
    _mm_storeu_pd(part2_.data() + 2 * i,
                  _mm_add_pd(_mm_loadu_pd(part2_.data() + 2 * i), _mm_mul_pd(d, d)));
  }
#else
  if (count_ == 0) {
    for (int a = 0; a < 6; ++a) ref_[a] = x_in[a];
  }
  for (int a = 0; a < 6; ++a) {
    const double d = x_in[a] - ref_[a];
    part_[a] += d;
    part2_[a] += d * d;
  }
#endif
  ++count_;
  if (++in_stride_ < stride_) return false;
  return EndStride(m2);
}

// Quantiles of positive values from a histogram binned on the double's
// exponent and 5 leading mantissa bits: 32 bins per octave over the whole
// double range, at most 3.2 % wide; bounded memory, deterministic.
class LogHistogram {
 public:
  LogHistogram();
  void Add(double v);
  long long count() const { return total_; }
  // The q-quantile (bin centre); 0 when empty or when more than q of the
  // values are 0. (Not const: it first counts the values still pending.)
  double Quantile(double q);

 private:
  static constexpr size_t kBins = size_t{1} << 16;
  // Values are kept as their bin (16 bits) and counted kPending at a time,
  // as runs of one bin. Counting each value as it came took a branch on
  // whether the bin changed: a moving variance crosses a bin every few
  // values, and the branch mispredicted about as often. StaticDetector adds
  // a value every row; so did the rest tracker before its strides, where at
  // 500 Hz that was a quarter of the row processing of a pose-column log.
  // The runs' ends are found 64 values at a time.
  static constexpr size_t kPending = 1024;
  // 512 KiB of counts, of which the values use a few octaves: a sparse
  // zeroed LargeBuffer faults in those pages only, where a std::vector
  // would clear all 128.
  long long* counts() const { return static_cast<long long*>(store_.data()); }
  [[gnu::noinline]] void CountPending();
  LargeBuffer store_;
  size_t lo_ = SIZE_MAX, hi_ = 0;  // occupied bin range
  long long zero_ = 0, total_ = 0;
  size_t n_pending_ = 0;
  // The pending bins, and room after them for RunEnds64, which reads up to
  // 64 values past the last (stale values, left out by a mask).
  std::array<uint16_t, kPending + 64> pending_{};
};

inline void LogHistogram::Add(double v) {
  ++total_;
  // Positive finite doubles are the bit patterns 1 .. 2^63 - 2^52 - 1 (sign
  // clear, exponent below all ones): one unsigned compare for !(v > 0),
  // infinities and NaNs.
  const uint64_t bits = std::bit_cast<uint64_t>(v);
  if (bits - 1 >= 0x7FEFFFFFFFFFFFFFull) {
    ++zero_;
    return;
  }
  // Their top bits (after the sign) order like the values; 11 exponent + 5
  // mantissa bits = 32 bins per octave (below 0xFFE0: 16 bits).
  pending_[n_pending_] = static_cast<uint16_t>(bits >> 47);
  if (++n_pending_ == kPending) CountPending();
}

// Streaming moving-variance detector (centred window).
class StaticDetector {
 public:
  StaticDetector(double rate_hz, const StaticDetectorOptions& options);
  // Next sample, in time order.
  void Add(double t, const double accel[3], const double gyro[3]);
  // A discontinuity (time gap, next file): windows do not span it.
  void Break();
  // The intervals at rest, with the floor and threshold used.
  StaticDetection Finish();

 private:
  // One or more consecutive samples: the largest metric, the mean gyroscope.
  struct Point {
    double t_first, t_last;
    float metric;
    bool break_before;
    uint32_t n;
    std::array<float, 3> gyro;
  };
  void Emit(double t, const std::array<float, 3>& gyro, double metric);
  void Compress();

  StaticDetectorOptions options_;
  MovingVariance mv_;
  std::vector<double> ring_t_;  // times of the window's samples
  std::vector<std::array<float, 3>> ring_g_;  // their gyroscope values
  size_t head_ = 0;
  bool pending_break_ = true;
  // Stored values.
  std::vector<Point> points_;
  size_t merge_ = 1;       // samples per point
  size_t in_current_ = 0;  // samples in points_.back()
  LogHistogram histogram_;
};

}  // namespace chambercal::ingest
