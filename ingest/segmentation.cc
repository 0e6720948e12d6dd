#include "ingest/segmentation.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>

namespace chambercal::ingest {
namespace {

// floor(x) as a bin index, clamped to +-2^62: a finite but absurd time or
// temperature in a log (t = 1e300 s) must not convert out of the range of
// long long (undefined behaviour); 2^62 leaves room for index + 1 and the
// halving in Coarsen().
long long FloorIndex(double x) {
  constexpr double kMax = 4611686018427387904.0;  // 2^62
  const double f = std::floor(x);
  if (!(f > -kMax)) return -(1LL << 62);  // NaN cannot occur (finite inputs); maps low
  if (!(f < kMax)) return 1LL << 62;
  return static_cast<long long>(f);
}

}  // namespace

// ------------------------------------------------------------ temperature
TemperatureTrace::TemperatureTrace(double bin_s, size_t max_bins)
    : bin_s_(bin_s > 0 ? bin_s : 1.0), max_bins_(std::max<size_t>(max_bins, 16)) {}

void TemperatureTrace::AddToNewBin(double t, double temp_c, const double* chamber_c) {
  NewBin(t, temp_c);
  AddTo(bins_.back(), t, temp_c, chamber_c);
  if (bins_.size() > max_bins_) Coarsen();
}

void TemperatureTrace::NewBin(double t, double temp_c) {
  if (!have_t0_) {
    have_t0_ = true;
    t0_ = t;
    // Address space only: pages are touched as bins are added, and the
    // vector never reallocates (no copy, no doubled peak).
    bins_.reserve(max_bins_ + 1);
  }
  const long long index = FloorIndex((t - t0_) / bin_s_);
  if (bins_.empty() || bins_.back().index != index) {
    Bin b;
    b.index = index;
    b.temp_min = b.temp_max = temp_c;
    bins_.push_back(b);
  }
  cur_lo_ = t0_ + static_cast<double>(index) * bin_s_;
  cur_hi_ = t0_ + static_cast<double>(index + 1) * bin_s_;
  // Rounding of the bounds must not put a sample in another bin than the
  // division does: shrink the cached range by a relative ulp margin.
  const double eps = 4 * std::numeric_limits<double>::epsilon() * (std::abs(t) + bin_s_);
  cur_lo_ += eps;
  cur_hi_ -= eps;
}

void TemperatureTrace::Coarsen() {
  bin_s_ *= 2;
  cur_lo_ = cur_hi_ = 0;  // recompute the current bin's range
  // In place: merged bin w is built from bins >= w.
  size_t w = 0;
  for (size_t r = 0; r < bins_.size(); ++r) {
    Bin b = bins_[r];
    const long long index = b.index >= 0 ? b.index / 2 : -((-b.index + 1) / 2);
    if (w > 0 && bins_[w - 1].index == index) {
      Bin& m = bins_[w - 1];
      m.n += b.n;
      m.t_sum += b.t_sum;
      m.temp_sum += b.temp_sum;
      m.n_chamber += b.n_chamber;
      m.chamber_sum += b.chamber_sum;
      m.temp_min = std::min(m.temp_min, b.temp_min);
      m.temp_max = std::max(m.temp_max, b.temp_max);
    } else {
      b.index = index;
      bins_[w++] = b;
    }
  }
  bins_.resize(w);
}

void TemperatureTrace::Decimate(size_t max_points, std::vector<double>* t_s,
                                std::vector<double>* temp_c, std::vector<double>* chamber_c) const {
  t_s->clear();
  temp_c->clear();
  chamber_c->clear();
  if (bins_.empty() || max_points == 0) return;
  const size_t group = (bins_.size() + max_points - 1) / max_points;
  bool all_chamber = true;
  std::vector<double> chamber;
  for (size_t i = 0; i < bins_.size(); i += group) {
    const size_t end = std::min(bins_.size(), i + group);
    long long n = 0, nc = 0;
    double ts = 0, temp = 0, ch = 0;
    for (size_t j = i; j < end; ++j) {
      n += bins_[j].n;
      ts += bins_[j].t_sum;
      temp += bins_[j].temp_sum;
      nc += bins_[j].n_chamber;
      ch += bins_[j].chamber_sum;
    }
    t_s->push_back(ts / static_cast<double>(n));
    temp_c->push_back(temp / static_cast<double>(n));
    if (nc == 0) all_chamber = false;
    chamber.push_back(nc > 0 ? ch / static_cast<double>(nc) : 0);
  }
  if (all_chamber) chamber_c->swap(chamber);
}

// ------------------------------------------------------------ plateaus
std::vector<double> TraceSlopes(const TemperatureTrace& trace, double window_s) {
  const auto& bins = trace.bins();
  const size_t n = bins.size();
  std::vector<double> slope(n, std::numeric_limits<double>::quiet_NaN());
  // Each bin's mean time, temperature and weight, once (not once per window
  // holding the bin).
  std::vector<double> t(n), y(n), wt(n);
  for (size_t i = 0; i < n; ++i) {
    t[i] = bins[i].t();
    y[i] = bins[i].temp();
    wt[i] = static_cast<double>(bins[i].n);
  }
  const double w = std::max(window_s, 4 * trace.bin_s());
  size_t lo = 0, hi = 0;  // window [lo, hi)
  for (size_t i = 0; i < n; ++i) {
    const double tc = t[i];
    while (lo < i && t[lo] < tc - w / 2) ++lo;
    if (hi < i) hi = i;
    while (hi < n && t[hi] <= tc + w / 2) ++hi;
    if (hi - lo < 3) continue;
    if (t[hi - 1] - t[lo] < w / 2) continue;  // too little data
    double sw = 0, st = 0, sy = 0, stt = 0, sty = 0;
    const double yc = y[i];
    for (size_t j = lo; j < hi; ++j) {
      const double wj = wt[j];
      const double tj = t[j] - tc;
      const double yj = y[j] - yc;
      sw += wj;
      st += wj * tj;
      sy += wj * yj;
      stt += wj * tj * tj;
      sty += wj * tj * yj;
    }
    const double den = sw * stt - st * st;
    if (den > 0) slope[i] = (sw * sty - st * sy) / den;
  }
  return slope;
}

std::vector<PlateauSpan> FindPlateaus(const TemperatureTrace& trace,
                                      const PlateauOptions& options) {
  const auto& bins = trace.bins();
  const std::vector<double> slope = TraceSlopes(trace, options.slope_window_s);
  const double max_rate = options.max_rate_c_per_min / 60.0;
  const double half = trace.bin_s() / 2;
  const double max_gap = std::max(options.slope_window_s, 2 * trace.bin_s());
  // Stable runs of bins [first, last].
  struct Run {
    size_t first, last;
  };
  std::vector<Run> runs;
  for (size_t i = 0; i < bins.size(); ++i) {
    const bool stable = !std::isnan(slope[i]) && std::abs(slope[i]) < max_rate;
    if (!stable) continue;
    if (!runs.empty() && runs.back().last + 1 == i && bins[i].t() - bins[i - 1].t() <= max_gap) {
      runs.back().last = i;
    } else {
      runs.push_back({i, i});
    }
  }
  auto mean_temp = [&](size_t a, size_t b) {
    double s = 0;
    long long n = 0;
    for (size_t j = a; j <= b; ++j) {
      s += bins[j].temp_sum;
      n += bins[j].n;
    }
    return s / static_cast<double>(n);
  };
  // Merge neighbours at the same temperature separated by a disturbance.
  std::vector<Run> merged;
  for (const Run& r : runs) {
    if (!merged.empty()) {
      Run& m = merged.back();
      const double ta = mean_temp(m.first, m.last), tb = mean_temp(r.first, r.last);
      const double tol = options.merge_tolerance_c;
      if (std::abs(ta - tb) < tol) {
        const double lo = std::min(ta, tb) - tol, hi = std::max(ta, tb) + tol;
        bool inside = true;
        for (size_t j = m.last + 1; j < r.first && inside; ++j) {
          inside = bins[j].temp_min >= lo && bins[j].temp_max <= hi;
        }
        if (inside) {
          m.last = r.last;
          continue;
        }
      }
    }
    merged.push_back(r);
  }
  // Extend each core while the temperature stays at the plateau.
  for (size_t k = 0; k < merged.size(); ++k) {
    Run& r = merged[k];
    const double mean = mean_temp(r.first, r.last);
    const double tol = options.edge_tolerance_c;
    const size_t floor_bin = k > 0 ? merged[k - 1].last + 1 : 0;
    const size_t ceil_bin = k + 1 < merged.size() ? merged[k + 1].first - 1 : bins.size() - 1;
    while (r.first > floor_bin && std::abs(bins[r.first - 1].temp() - mean) <= tol &&
           bins[r.first].t() - bins[r.first - 1].t() <= max_gap) {
      --r.first;
    }
    while (r.last < ceil_bin && std::abs(bins[r.last + 1].temp() - mean) <= tol &&
           bins[r.last + 1].t() - bins[r.last].t() <= max_gap) {
      ++r.last;
    }
  }
  std::vector<PlateauSpan> spans;
  for (const Run& r : merged) {
    PlateauSpan s;
    s.t_start_s = bins[r.first].t() - half;
    s.t_end_s = bins[r.last].t() + half;
    if (s.t_end_s - s.t_start_s < options.min_duration_s) continue;
    s.temp_c = mean_temp(r.first, r.last);
    spans.push_back(s);
  }
  return spans;
}

int FindSpan(const std::vector<PlateauSpan>& spans, double t) {
  auto it = std::upper_bound(spans.begin(), spans.end(), t,
                             [](double v, const PlateauSpan& s) { return v < s.t_start_s; });
  if (it == spans.begin()) return -1;
  --it;
  return t <= it->t_end_s ? static_cast<int>(it - spans.begin()) : -1;
}

std::vector<int> GroupRampRuns(const std::vector<RunSpan>& runs, const TemperatureTrace& trace,
                               const PlateauOptions& options, std::vector<PlateauSpan>* plateaus) {
  plateaus->clear();
  std::vector<int> index(runs.size(), -1);
  if (!(options.ramp_bin_c > 0)) return index;
  const std::vector<double> slope = TraceSlopes(trace, options.slope_window_s);
  const auto& bins = trace.bins();
  const double max_rate = options.max_rate_c_per_min / 60.0;
  long long prev_bin = std::numeric_limits<long long>::min();
  int prev_dir = 0;
  std::vector<double> weight;
  for (size_t k = 0; k < runs.size(); ++k) {
    const RunSpan& r = runs[k];
    const long long b = FloorIndex((r.temp_c - options.ramp_origin_c) / options.ramp_bin_c);
    const double mid = 0.5 * (r.t_start_s + r.t_end_s);
    int dir = prev_dir;
    if (!bins.empty()) {
      auto it =
          std::lower_bound(bins.begin(), bins.end(), mid,
                           [](const TemperatureTrace::Bin& bin, double v) { return bin.t() < v; });
      size_t j = static_cast<size_t>(std::min<std::ptrdiff_t>(
          it - bins.begin(), static_cast<std::ptrdiff_t>(bins.size()) - 1));
      if (j > 0 && std::abs(bins[j - 1].t() - mid) < std::abs(bins[j].t() - mid)) --j;
      if (!std::isnan(slope[j]) && std::abs(slope[j]) >= max_rate) dir = slope[j] > 0 ? 1 : -1;
    }
    if (plateaus->empty() || b != prev_bin || dir != prev_dir) {
      PlateauSpan s;
      s.t_start_s = r.t_start_s;
      s.t_end_s = r.t_end_s;
      s.temp_c = 0;
      plateaus->push_back(s);
      weight.push_back(0);
    }
    PlateauSpan& s = plateaus->back();
    s.t_end_s = r.t_end_s;
    const double w = std::max(r.t_end_s - r.t_start_s, 1e-9);
    s.temp_c += w * r.temp_c;
    weight.back() += w;
    index[k] = static_cast<int>(plateaus->size()) - 1;
    prev_bin = b;
    prev_dir = dir;
  }
  for (size_t i = 0; i < plateaus->size(); ++i) (*plateaus)[i].temp_c /= weight[i];
  return index;
}

// ------------------------------------------------------------ static intervals
MovingVariance::MovingVariance(size_t window) : window_(std::max<size_t>(window, 2)) {
  ring_.resize(window_);
  inv_w_ = 1.0 / static_cast<double>(window_);
  inv_w1_ = 1.0 / static_cast<double>(window_ - 1);
}

void MovingVariance::Reset() {
  count_ = 0;
  head_ = 0;
}

void MovingVariance::Recompute() {
#if defined(__SSE2__)
  // Axes x and y in the lanes of one register, z in the scalar lane: each
  // axis sums the ring in the same order as the plain loop below.
  const __m128d r01 = _mm_loadu_pd(ref_.data()), r2 = _mm_load_sd(ref_.data() + 2);
  __m128d s01 = _mm_setzero_pd(), s2 = _mm_setzero_pd();
  __m128d q01 = _mm_setzero_pd(), q2 = _mm_setzero_pd();
  const double* x = ring_.front().data();
  for (size_t i = 0; i < window_; ++i, x += 3) {
    const __m128d d01 = _mm_sub_pd(_mm_loadu_pd(x), r01);
    const __m128d d2 = _mm_sub_sd(_mm_load_sd(x + 2), r2);
    s01 = _mm_add_pd(s01, d01);
    s2 = _mm_add_sd(s2, d2);
    q01 = _mm_add_pd(q01, _mm_mul_pd(d01, d01));
    q2 = _mm_add_sd(q2, _mm_mul_sd(d2, d2));
  }
  _mm_storeu_pd(sum_.data(), s01);
  _mm_store_sd(sum_.data() + 2, s2);
  _mm_storeu_pd(sum2_.data(), q01);
  _mm_store_sd(sum2_.data() + 2, q2);
#else
  sum_ = {0, 0, 0};
  sum2_ = {0, 0, 0};
  for (size_t i = 0; i < window_; ++i) {
    for (int a = 0; a < 3; ++a) {
      const double d = ring_[i][a] - ref_[a];
      sum_[a] += d;
      sum2_[a] += d * d;
    }
  }
#endif
  since_recompute_ = 0;
}

StridedMovingVariance6::StridedMovingVariance6(size_t window, size_t stride)
    : stride_(std::max<size_t>(stride, 1)) {
  blocks_ = std::max<size_t>(2, static_cast<size_t>(std::llround(static_cast<double>(window) /
                                                                 static_cast<double>(stride_))));
  ring_.resize(blocks_);
  inv_w_ = 1.0 / static_cast<double>(blocks_ * stride_);
  inv_w1_ = 1.0 / static_cast<double>(blocks_ * stride_ - 1);
}

bool StridedMovingVariance6::EndStride(double m2[2]) {
  in_stride_ = 0;
  std::array<double, 12>& slot = ring_[head_];
  const bool full = strides_ >= blocks_;
  for (int a = 0; a < 6; ++a) {
    if (full) {
      sum_[a] -= slot[a];
      sum2_[a] -= slot[6 + a];
    } else if (strides_ == 0) {
      sum_[a] = sum2_[a] = 0;
    }
    slot[a] = part_[a];
    slot[6 + a] = part2_[a];
    sum_[a] += part_[a];
    sum2_[a] += part2_[a];
  }
  part_ = {};
  part2_ = {};
  ++strides_;
  head_ = head_ + 1 == blocks_ ? 0 : head_ + 1;
  if (strides_ < blocks_) return false;
  // Once per window (the ring wrapped), the totals afresh from the ring: the
  // running ones drift by a rounding per stride.
  if (head_ == 0) {
    sum_ = {};
    sum2_ = {};
    for (const std::array<double, 12>& r : ring_) {
      for (int a = 0; a < 6; ++a) {
        sum_[a] += r[a];
        sum2_[a] += r[6 + a];
      }
    }
  }
  double n[6];
  for (int a = 0; a < 6; ++a) {
    const double var = std::max(0.0, (sum2_[a] - sum_[a] * sum_[a] * inv_w_) * inv_w1_);
    n[a] = var * var;
  }
  m2[0] = (n[0] + n[1]) + n[2];
  m2[1] = (n[3] + n[4]) + n[5];
  return true;
}

LogHistogram::LogHistogram() : store_(kBins * sizeof(long long), LargeBuffer::kZeroedSparse) {}

namespace {
// Bit j set where p[j + 1] differs from p[j] (j = 0..63): where a run of
// equal values ends. Reads p[0 .. 64].
inline uint64_t RunEnds64(const uint16_t* p) {
  uint64_t ends = 0;
#if defined(__SSE2__)
  for (int k = 0; k < 64; k += 16) {
    const auto* q = reinterpret_cast<const __m128i*>(p + k);
    const __m128i e0 = _mm_cmpeq_epi16(
        _mm_loadu_si128(q), _mm_loadu_si128(reinterpret_cast<const __m128i*>(p + k + 1)));
    const __m128i e1 = _mm_cmpeq_epi16(
        _mm_loadu_si128(q + 1), _mm_loadu_si128(reinterpret_cast<const __m128i*>(p + k + 9)));
    // One byte per value (0xFF: equal), then one bit.
    const auto equal = static_cast<uint32_t>(_mm_movemask_epi8(_mm_packs_epi16(e0, e1)));
    ends |= static_cast<uint64_t>(~equal & 0xFFFFu) << k;
  }
#else
  for (int j = 0; j < 64; ++j) ends |= static_cast<uint64_t>(p[j + 1] != p[j]) << j;
#endif
  return ends;
}
}  // namespace

void LogHistogram::CountPending() {
  const size_t n = n_pending_;
  if (n == 0) return;
  long long* c = counts();
  size_t lo = lo_, hi = hi_;
  const auto count_run = [&](size_t bin, long long length) {
    c[bin] += length;
    lo = std::min(lo, bin);
    hi = std::max(hi, bin);
  };
  size_t run_start = 0;  // the current run: values run_start .. of bin pending_[run_start]
  for (size_t base = 0; base < n; base += 64) {
    uint64_t ends = RunEnds64(pending_.data() + base);
    // Only ends before the last value count (the values past it are stale).
    if (n - base <= 64) ends &= (uint64_t{1} << (n - base - 1)) - 1;
    while (ends != 0) {
      const size_t end = base + static_cast<size_t>(std::countr_zero(ends));  // last of its run
      count_run(pending_[run_start], static_cast<long long>(end + 1 - run_start));
      run_start = end + 1;
      ends &= ends - 1;
    }
  }
  count_run(pending_[run_start], static_cast<long long>(n - run_start));
  lo_ = lo;
  hi_ = hi;
  n_pending_ = 0;
}

double LogHistogram::Quantile(double q) {
  if (total_ == 0) return 0;
  CountPending();
  const long long target = static_cast<long long>(std::floor(q * static_cast<double>(total_)));
  long long seen = zero_;
  if (seen > target) return 0;
  for (size_t b = lo_; b <= hi_ && b < kBins; ++b) {
    seen += counts()[b];
    if (seen > target) {
      // Centre of the bin: the next mantissa bit set.
      return std::bit_cast<double>((static_cast<uint64_t>(b) << 47) | (uint64_t{1} << 46));
    }
  }
  return 0;
}

StaticDetector::StaticDetector(double rate_hz, const StaticDetectorOptions& options)
    : options_(options),
      mv_(static_cast<size_t>(std::max(3.0, std::round(options.window_s * rate_hz)))) {
  ring_t_.resize(mv_.window());
  ring_g_.resize(mv_.window());
}

void StaticDetector::Break() {
  mv_.Reset();
  head_ = 0;
  pending_break_ = true;
}

void StaticDetector::Add(double t, const double accel[3], const double gyro[3]) {
  const size_t w = mv_.window();
  ring_t_[head_] = t;
  ring_g_[head_] = {static_cast<float>(gyro[0]), static_cast<float>(gyro[1]),
                    static_cast<float>(gyro[2])};
  head_ = head_ + 1 == w ? 0 : head_ + 1;
  const double metric = mv_.Add(accel);
  if (metric < 0) return;
  // The window ending at this sample is centred on the sample w/2 back.
  const size_t centre = (head_ + w - 1 - w / 2) % w;
  Emit(ring_t_[centre], ring_g_[centre], metric);
}

namespace {

// Merges b into a (a's samples come first).
template <typename P>
void MergeInto(P& a, const P& b) {
  a.t_last = b.t_last;
  a.metric = std::max(a.metric, b.metric);
  const float wb = static_cast<float>(b.n) / static_cast<float>(a.n + b.n);
  for (int k = 0; k < 3; ++k) a.gyro[k] += wb * (b.gyro[k] - a.gyro[k]);
  a.n += b.n;
}

}  // namespace

void StaticDetector::Emit(double t, const std::array<float, 3>& gyro, double metric) {
  histogram_.Add(metric);
  const Point point{t, t, static_cast<float>(metric), pending_break_, 1, gyro};
  if (!points_.empty() && !pending_break_ && in_current_ < merge_) {
    MergeInto(points_.back(), point);
    ++in_current_;
  } else {
    points_.push_back(point);
    in_current_ = 1;
    pending_break_ = false;
  }
  if (points_.size() > options_.max_points) Compress();
}

void StaticDetector::Compress() {
  std::vector<Point> out;
  out.reserve(points_.size() / 2 + 1);
  for (size_t i = 0; i < points_.size(); ++i) {
    out.push_back(points_[i]);
    if (i + 1 < points_.size() && !points_[i + 1].break_before) {
      MergeInto(out.back(), points_[i + 1]);
      ++i;
    }
  }
  points_.swap(out);
  merge_ *= 2;
  in_current_ = merge_;  // start a new point next
}

StaticDetection StaticDetector::Finish() {
  StaticDetection out;
  const double floor = histogram_.Quantile(options_.floor_quantile);
  const double thr =
      options_.threshold > 0 ? options_.threshold : options_.threshold_factor * floor;
  out.noise_floor = floor;
  out.threshold = thr;
  // Quiet intervals and their gyroscope means.
  std::vector<StaticInterval> quiet;
  std::vector<std::array<double, 3>> gyro;
  bool open = false;
  StaticInterval cur;
  std::array<double, 3> sum{};
  double n = 0;
  auto close = [&] {
    if (open && cur.t_end_s - cur.t_start_s >= options_.min_duration_s) {
      quiet.push_back(cur);
      gyro.push_back({sum[0] / n, sum[1] / n, sum[2] / n});
    }
    open = false;
  };
  for (const Point& p : points_) {
    if (p.break_before) close();
    if (static_cast<double>(p.metric) < thr) {
      if (!open) {
        open = true;
        cur.t_start_s = p.t_first;
        sum = {};
        n = 0;
      }
      cur.t_end_s = p.t_last;
      for (int k = 0; k < 3; ++k) sum[k] += static_cast<double>(p.n) * p.gyro[k];
      n += p.n;
    } else {
      close();
    }
  }
  close();
  const std::vector<bool> rest =
      RestingIntervals(gyro, options_.max_turn_rate, options_.turn_neighbours);
  for (size_t i = 0; i < quiet.size(); ++i) {
    if (rest[i]) {
      out.intervals.push_back(quiet[i]);
    } else {
      ++out.turning;
    }
  }
  return out;
}

std::vector<bool> RestingIntervals(const std::vector<std::array<double, 3>>& gyro_means,
                                   const std::array<double, 3>& max_rate, int neighbours) {
  const int n = static_cast<int>(gyro_means.size());
  std::vector<bool> rest(gyro_means.size(), true);
  if (!(max_rate[0] > 0 && max_rate[1] > 0 && max_rate[2] > 0)) return rest;
  auto near = [&](const std::array<double, 3>& a, const std::array<double, 3>& b) {
    double d2 = 0;
    for (int k = 0; k < 3; ++k) d2 += std::pow((a[k] - b[k]) / max_rate[k], 2);
    return d2 <= 1;
  };
  for (int i = 0; i < n; ++i) {
    const int lo = std::max(0, i - neighbours), hi = std::min(n - 1, i + neighbours);
    int best = i, best_count = 0;
    for (int j = lo; j <= hi; ++j) {
      int count = 0;
      for (int l = lo; l <= hi; ++l) count += near(gyro_means[j], gyro_means[l]) ? 1 : 0;
      if (count > best_count) {
        best = j;
        best_count = count;
      }
    }
    std::array<double, 3> level{};
    for (int l = lo; l <= hi; ++l) {
      if (!near(gyro_means[best], gyro_means[l])) continue;
      for (int k = 0; k < 3; ++k) level[k] += gyro_means[l][k] / best_count;
    }
    rest[i] = near(gyro_means[i], level);
  }
  return rest;
}

}  // namespace chambercal::ingest
