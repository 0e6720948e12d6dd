#include "ingest/ingest.h"

#include <Eigen/Geometry>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <future>
#include <limits>
#include <optional>
#include <sstream>
#include <system_error>
#include <thread>
#include <utility>

#include "core/error.h"
#include "core/gravity.h"
#include "core/pose_plan.h"
#include "core/profile.h"
#include "core/text_util.h"
#include "ingest/ingest_internal.h"
#include "ingest/large_buffer.h"

namespace chambercal::ingest {

using namespace internal;  // the steps' shared types (ingest_internal.h)

const char* internal::ReasonName(int r) {
  static const char* kNames[kNumReasons] = {
      "moving",    "saturated",       "temp_glitch",        "settling",
      "short_run", "outside_plateau", "unmatched_timestamp", "clipped",
      "pose_label"};
  return kNames[r];
}

namespace {

std::string Stem(const std::string& path) {
  std::filesystem::path p(path);
  if (p.extension() == ".gz") p = p.stem();
  return p.stem().string();
}

std::string Human(double v) {
  char buf[32];
  if (v >= 1e9) {
    std::snprintf(buf, sizeof(buf), "%.2fG", v / 1e9);
  } else if (v >= 1e6) {
    std::snprintf(buf, sizeof(buf), "%.2fM", v / 1e6);
  } else if (v >= 1e4) {
    std::snprintf(buf, sizeof(buf), "%.1fk", v / 1e3);
  } else {
    std::snprintf(buf, sizeof(buf), "%.0f", v);
  }
  return buf;
}

// Where a row came from, for error messages.
struct Origin {
  const LogReader* reader = nullptr;
  const RowBatch* batch = nullptr;
};

// True when any of the six values is <= its lo or >= its hi (the saturation
// test of every row; two compares per value, in 128-bit lanes with SSE2).
inline bool AtOrBeyond(const std::array<double, 6>& v, const std::array<double, 6>& lo,
                       const std::array<double, 6>& hi) {
#if defined(__SSE2__)
  __m128d bad = _mm_setzero_pd();
  for (int i = 0; i < 6; i += 2) {
    const __m128d x = _mm_loadu_pd(v.data() + i);
    bad = _mm_or_pd(bad, _mm_or_pd(_mm_cmple_pd(x, _mm_loadu_pd(lo.data() + i)),
                                   _mm_cmpge_pd(x, _mm_loadu_pd(hi.data() + i))));
  }
  return _mm_movemask_pd(bad) != 0;
#else
  bool out = false;
  for (int i = 0; i < 6; ++i) out |= (v[i] <= lo[i]) | (v[i] >= hi[i]);
  return out;
#endif
}

// Running mean and covariance of one run: sums of offsets from its first
// row (exact enough, and deterministic).
struct RunAcc {
  bool active = false;
  int key = -1;
  int pose = -1;
  bool is_static = false;
  double t_first_row = 0;
  long long n = 0;
  long long bad_rows = 0;  // bad lines skipped between its rows
  double t_start = 0, t_end = 0;
  double temp_sum = 0, temp_min = 0, temp_max = 0;
  std::array<double, 6> ref{}, s1{};
  std::array<double, 12> s2{};
  std::array<double, 3> last_gyro{};
  double last_t = 0;
  // AddDiagonal (the rests, whose covariance only enters through its trace):
  // the squares alone, the same sums as s2's diagonal.
  bool diagonal_only = false;
  std::array<double, 6> sq{};

  // What Add and AddDiagonal share: the row count, first row, times and
  // temperature sums.
  void Count(double t, const std::array<double, 6>& v, double temp) {
    if (n == 0) {
      ref = v;
      t_start = t;
      temp_min = temp_max = temp;
    }
    ++n;
    t_end = t;
    temp_sum += temp;
    temp_min = std::min(temp_min, temp);
    temp_max = std::max(temp_max, temp);
  }

  // Add without the products of different axes (Stats then gives a diagonal
  // covariance); the diagonal, the means and the rest as Add.
  void AddDiagonal(double t, const std::array<double, 6>& v, double temp, double d_out[6]) {
    Count(t, v, temp);
#if defined(__SSE2__)
    for (int i = 0; i < 6; i += 2) {
      const __m128d d = _mm_sub_pd(_mm_loadu_pd(v.data() + i), _mm_loadu_pd(ref.data() + i));
      _mm_storeu_pd(s1.data() + i, _mm_add_pd(_mm_loadu_pd(s1.data() + i), d));
      _mm_storeu_pd(sq.data() + i, _mm_add_pd(_mm_loadu_pd(sq.data() + i), _mm_mul_pd(d, d)));
      _mm_storeu_pd(d_out + i, d);
    }
#else
    for (int i = 0; i < 6; ++i) {
      const double d = v[i] - ref[i];
      s1[i] += d;
      sq[i] += d * d;
      d_out[i] = d;
    }
#endif
    last_t = t;
  }

  // Adds a row; `d` receives the offsets from the run's first row.
  void Add(const LogRow& row, double temp, double d[6]) { Add(row.t, row.v, temp, d); }
  void Add(double t, const std::array<double, 6>& v, double temp, double d_out[6]) {
    Count(t, v, temp);
#if defined(__SSE2__)
    // The same products and sums as the loops below, two per instruction.
    // The row is read once into registers (a local copy of it, read back
    // at other offsets, waited for store forwarding).
    const __m128d v01 = _mm_loadu_pd(v.data()), v23 = _mm_loadu_pd(v.data() + 2),
                  v45 = _mm_loadu_pd(v.data() + 4);
    const __m128d d01 = _mm_sub_pd(v01, _mm_loadu_pd(ref.data()));
    const __m128d d23 = _mm_sub_pd(v23, _mm_loadu_pd(ref.data() + 2));
    const __m128d d45 = _mm_sub_pd(v45, _mm_loadu_pd(ref.data() + 4));
    _mm_storeu_pd(s1.data(), _mm_add_pd(_mm_loadu_pd(s1.data()), d01));
    _mm_storeu_pd(s1.data() + 2, _mm_add_pd(_mm_loadu_pd(s1.data() + 2), d23));
    _mm_storeu_pd(s1.data() + 4, _mm_add_pd(_mm_loadu_pd(s1.data() + 4), d45));
    _mm_storeu_pd(d_out, d01);
    _mm_storeu_pd(d_out + 2, d23);
    _mm_storeu_pd(d_out + 4, d45);
    // Sensor (x0 x1 x2): q0 q1 = x0 x0, x0 x1; q2 q3 = x0 x2, x1 x1;
    // q4 q5 = x1 x2, x2 x2.
    const auto products = [](__m128d x01, __m128d x2, double* q) {
      const __m128d x00 = _mm_unpacklo_pd(x01, x01), x22 = _mm_unpacklo_pd(x2, x2);
      const __m128d x21 = _mm_shuffle_pd(x2, x01, 2), x12 = _mm_shuffle_pd(x01, x2, 1);
      _mm_storeu_pd(q, _mm_add_pd(_mm_loadu_pd(q), _mm_mul_pd(x00, x01)));
      _mm_storeu_pd(q + 2, _mm_add_pd(_mm_loadu_pd(q + 2), _mm_mul_pd(x01, x21)));
      _mm_storeu_pd(q + 4, _mm_add_pd(_mm_loadu_pd(q + 4), _mm_mul_pd(x12, x22)));
    };
    products(d01, d23, s2.data());
    products(_mm_shuffle_pd(d23, d45, 1), _mm_unpackhi_pd(d45, d45), s2.data() + 6);
    _mm_storeh_pd(last_gyro.data(), v23);
    _mm_storeu_pd(last_gyro.data() + 1, v45);
#else
    double d[6];
    for (int i = 0; i < 6; ++i) {
      d[i] = v[i] - ref[i];
      s1[i] += d[i];
    }
    for (int s = 0; s < 2; ++s) {
      const double* x = d + 3 * s;
      double* q = s2.data() + 6 * s;
      q[0] += x[0] * x[0];
      q[1] += x[0] * x[1];
      q[2] += x[0] * x[2];
      q[3] += x[1] * x[1];
      q[4] += x[1] * x[2];
      q[5] += x[2] * x[2];
    }
    for (int i = 0; i < 6; ++i) d_out[i] = d[i];
    last_gyro = {v[3], v[4], v[5]};
#endif
    last_t = t;
  }

  PoseStats Stats(bool has_temp) const {
    PoseStats s;
    s.pose = pose;
    s.n_samples = n;
    s.bad_rows = bad_rows;
    s.t_start_s = t_start;
    s.t_end_s = t_end;
    const double nd = static_cast<double>(n);
    s.temp_c = has_temp ? temp_sum / nd : 0;
    for (int k = 0; k < 2; ++k) {
      const double* m1 = s1.data() + 3 * k;
      const double* q = s2.data() + 6 * k;
      double full[3][3] = {{q[0], q[1], q[2]}, {q[1], q[3], q[4]}, {q[2], q[4], q[5]}};
      if (diagonal_only) {
        for (int i = 0; i < 3; ++i) full[i][i] = sq[3 * k + i];
      }
      for (int i = 0; i < 3; ++i) {
        s.mean[k][i] = ref[3 * k + i] + m1[i] / nd;
        for (int j = 0; j < 3; ++j) {
          s.cov[k](i, j) = n > 1 && (i == j || !diagonal_only)
                               ? (full[i][j] - m1[i] * m1[j] / nd) / (nd - 1)
                               : 0;
        }
      }
    }
    return s;
  }
};

// A static run for its Allan deviation, in bounded memory: float offsets
// from the run's first row (exact for counts up to 2^24, 1e-7 relative
// otherwise, far below the noise), at most `cap` points per axis. While the
// run fits, a point is a sample; when the buffer is full, neighbouring
// points are averaged in pairs and every later point is the mean of twice as
// many samples. So the whole run enters, however long, and the curve starts
// at tau = block / rate: the overlapping estimator for cluster sizes that
// are multiples of the block, on the cluster starts that are (the terms it
// leaves out are almost copies of their neighbours for clusters of several
// blocks). The memory, 6 x cap floats, does not depend on the run length.
struct AllanBuffer {
  // At most `cap` points (>= 2, even: IngestOptions::allan_max_points is a
  // power of two; see AllanCap).
  explicit AllanBuffer(size_t cap) : cap_(cap) {}

  size_t points = 0;  // complete points stored
  size_t block = 1;   // samples per point
  size_t n = 0;       // samples added (points * block + partial_n)
  std::array<double, 6> partial{};
  size_t partial_n = 0;
  double t0 = 0, t1 = 0;

  void Clear() {
    points = 0;
    block = 1;
    n = 0;
    partial = {};  // a run that ended inside a point left its sums here
    partial_n = 0;
  }
  [[gnu::always_inline]] void Add(double t, const double d[6]) {
    if (n == 0) t0 = t;
    t1 = t;
    ++n;
    if (block == 1) {
      Push(d);
      return;
    }
    for (int i = 0; i < 6; ++i) partial[i] += d[i];
    if (++partial_n == block) {
      double m[6];
      const double inv = 1.0 / static_cast<double>(block);
      for (int i = 0; i < 6; ++i) m[i] = partial[i] * inv;
      partial = {};
      partial_n = 0;
      Push(m);
    }
  }
  // Back to the first `samples` samples (a rest rolled back to a
  // checkpoint that ended at time t_at): whole points only.
  void Truncate(size_t samples, double t_at) {
    if (samples >= n) return;
    const size_t keep = std::min(points, samples / block);
    const size_t kept = keep * block;
    // Time of the last kept sample, on the mean step up to the checkpoint.
    t1 = samples > 1 && kept > 0
             ? t0 + (t_at - t0) * static_cast<double>(kept - 1) / static_cast<double>(samples - 1)
             : t0;
    points = keep;
    n = kept;
    partial = {};
    partial_n = 0;
  }
  // `two_threads`: the gyroscope's curve on a thread of its own, beside the
  // accelerometer's (the same curves). For the curves computed after the
  // last row, which no parse thread overlaps: there the two sensors' curves
  // would otherwise run one after the other.
  NoiseStats Compute(const AllanOptions& options, bool two_threads = false) const {
    const double rate = static_cast<double>(n - 1) / (t1 - t0);  // samples per second
    NoiseStats ns;
    ns.t_start_s = t0;
    ns.t_end_s = t1;
    const auto curve = [&](int k) {
      return ComputeAllanCurve<float>({Channel(3 * k), Channel(3 * k + 1), Channel(3 * k + 2)},
                                      points, rate / static_cast<double>(block), options, 6);
    };
    // (A std::async future waits for its thread when destroyed, also when
    // the accelerometer's curve throws; get() rethrows the gyroscope's.)
    std::future<AllanCurve> gyro;
    if (two_threads) {
      try {
        gyro = std::async(std::launch::async, curve, 1);
      } catch (const std::system_error&) {
        // No thread to be had: both curves here.
      }
    }
    ns.sensor[0] = curve(0);
    ns.sensor[1] = gyro.valid() ? gyro.get() : curve(1);
    return ns;
  }

 private:
  const float* Channel(int i) const {
    const auto* p = static_cast<const float*>(store_.data());
    return p == nullptr ? nullptr : p + i;  // no point yet: nothing to offset
  }
  [[gnu::always_inline]] void Push(const double d[6]) {
    // One allocation at the first point, whatever the run's length. The six
    // values of a point side by side: one short run of stores per row (six
    // arrays took six cache lines, and a call).
    if (store_.data() == nullptr) store_ = LargeBuffer(6 * cap_ * sizeof(float));
    float* p = static_cast<float*>(store_.data()) + 6 * points;
    for (int i = 0; i < 6; ++i) p[i] = static_cast<float>(d[i]);
    if (++points == cap_) Halve();
  }
  // Full: neighbouring points averaged in pairs.
  [[gnu::noinline]] void Halve() {
    auto* b = static_cast<float*>(store_.data());
    for (size_t j = 0; j < cap_ / 2; ++j) {
      for (int i = 0; i < 6; ++i) {
        b[6 * j + i] =
            static_cast<float>(0.5 * (static_cast<double>(b[12 * j + i]) + b[12 * j + 6 + i]));
      }
    }
    points = cap_ / 2;
    block *= 2;
  }
  size_t cap_;
  LargeBuffer store_;  // point j's six values at [6 j, 6 j + 6)
};

// Points an AllanBuffer holds before it averages pairs: the largest power of
// two within IngestOptions::allan_max_points, at least 2 min_samples.
size_t AllanCap(const IngestOptions& o) {
  size_t cap = std::max<size_t>(2 * o.allan.min_samples, 4);
  while (cap * 2 <= o.allan_max_points) cap *= 2;
  return cap;
}

// Rows per evaluation of the rest tracker's window variances
// (IngestOptions::rest_stride; 0: a 64th of the window, 1 to 8 rows).
size_t RestStride(const IngestOptions& o, size_t window) {
  if (o.rest_stride > 0) return o.rest_stride;
  return std::clamp<size_t>(window / 64, 1, 8);
}

// Computes an Allan curve only for a run longer than every earlier run of
// the same "visit" (consecutive runs within tolerance of the visit's first
// temperature), so that the longest static run of each plateau has one
// without keeping the samples of every run.
struct VisitTracker {
  bool have = false;
  double temp = 0;
  long long best = 0;
  bool Wants(double temp_c, long long n, double tolerance) {
    if (!have || std::abs(temp_c - temp) > tolerance) {
      have = true;
      temp = temp_c;
      best = 0;
    }
    if (n <= best) return false;
    best = n;
    return true;
  }
};

// The rests of a pose-column log: runs of rows labelled -1 (moving) whose
// trailing-window variance stays at the noise floor, candidates for the
// noise statistics, validated against the plateau's static runs at the end.
// A labelled row (or a gap) interrupts the rest tracking.
class RestTracker {
 public:
  RestTracker(const IngestOptions& o, bool has_temp, size_t window, size_t allan_cap)
      : o_(o),
        has_temp_(has_temp),
        rest_visit_(allan_cap),
        rest_buf_(allan_cap),
        rest_window_(window) {
    mv_.emplace(window, RestStride(o, window));
    // (In metric values: one per stride.)
    for (RestChannel& ch : rest_ch_) {
      ch.until_floor = static_cast<long long>(4 * mv_->window() / mv_->stride());
    }
  }

  void Interrupt() {
    if (mv_->count() == 0) return;
    mv_->Reset();
    stride_quiet_ = false;
    CloseRest(true);
  }

  // Rows labelled -1 only.
  [[gnu::always_inline]] void Track(double t, const std::array<double, 6>& v, double temp,
                                    bool eligible) {
    // Quiet: both sensors' trailing-window variance below factor x their
    // floor (the gyroscope catches the slow start of a move that leaves the
    // accelerometer almost unchanged, e.g. a turn about the vertical).
    // Compared squared: norm2 < factor^2 floor2, floor2 the quantile of norm2.
    // The variances come once per stride (IngestOptions::rest_stride), and
    // each row takes the verdict of the last window ended at or before it.
    double m2s[2];
    if (mv_->Add(v.data(), m2s)) {
      bool quiet = true;
      for (int k = 0; k < 2; ++k) {
        RestChannel& ch = rest_ch_[k];
        const double m2 = m2s[k];
        ch.hist.Add(m2);
        // The floor: first after 4 windows of values, then every 1024 rows
        // (every value while it is 0).
        if (--ch.until_floor == 0) {
          ch.floor2 = ch.hist.Quantile(o_.detector.floor_quantile);
          ch.until_floor = ch.floor2 == 0
                               ? 1
                               : static_cast<long long>(std::max<size_t>(1, 1024 / mv_->stride()));
          const double f2 = o_.detector.threshold_factor * o_.detector.threshold_factor;
          ch.limit2 = ch.floor2 > 0 ? f2 * ch.floor2 : 0;
        }
        // (m2 < limit2 is false while the floor is 0.)
        quiet = quiet && m2 < ch.limit2;
      }
      stride_quiet_ = quiet;
    }
    if (!(eligible && stride_quiet_)) {
      CloseRest(true);
      return;
    }
    // A rest is isothermal: it restarts when a window's temperature has
    // moved (checked as each window ends, before its checkpoint).
    if (rest_.active && rest_phase_ == 0 && has_temp_ && TemperatureMoved()) CloseRest(false);
    if (!rest_.active) {
      rest_ = RunAcc{};
      rest_.diagonal_only = true;  // the rests' covariance enters through its trace only
      rest_.active = true;
      rest_.is_static = true;
      rest_buf_.Clear();
      rest_t0_ = t;
      rest_temp0_ = temp;
      rest_phase_ = 0;
      rest_fit_ = {0, 0, 0, 0};
      rest_ckpt_[0].valid = rest_ckpt_[1].valid = false;
    }
    // Checkpoints every window: when motion ends the rest, it rolls back to
    // the checkpoint at least one window old, dropping the rows just before
    // the detected motion (its slow start).
    if (rest_phase_ == 0) {  // rest_.n % rest_window_ == 0
      rest_ckpt_[0] = rest_ckpt_[1];
      rest_ckpt_[1] = {true, rest_, rest_fit_, rest_buf_.n, rest_buf_.t1};
    }
    double d[6];
    rest_.AddDiagonal(t, v, temp, d);
    rest_buf_.Add(t, d);
    if (++rest_phase_ == rest_window_) rest_phase_ = 0;
    const double dt = t - rest_t0_, dy = temp - rest_temp0_;
    rest_fit_[0] += dt;
    rest_fit_[1] += dy;
    rest_fit_[2] += dt * dt;
    rest_fit_[3] += dt * dy;
  }

  // True when the mean temperature of the window just ended differs from
  // the mean of the rest before it by more than edge_tolerance_c / 2 (so a
  // rest in a ramp spans about edge_tolerance_c). Means, not single rows,
  // and the rest's mean, not its first row: a rest that began in the tail
  // of a ramp takes the level of the soak after it as the soak's rows come
  // to outnumber the tail's (within a few windows), and from then on a
  // clean soak is cut only by a window mean straying almost
  // edge_tolerance_c / 2 (40 sigma for 1 s of 50 rows with 0.02 deg C
  // noise). A row against the rest's first row, which may lie in the ramp,
  // cut soaks at a 3-sigma row of temperature noise.
  bool TemperatureMoved() const {
    const RestCheckpoint& before = rest_ckpt_[1];  // one window ago
    if (before.acc.n == 0) return false;
    const double m = static_cast<double>(before.acc.n);
    const double w = static_cast<double>(rest_.n - before.acc.n);
    // |window sum / w - sum before / m| > h, without the divisions.
    const double h = 0.5 * o_.plateau.edge_tolerance_c;
    return std::abs((rest_fit_[1] - before.fit[1]) * m - before.fit[1] * w) > h * w * m;
  }

  // Ends the current rest; `rollback` drops its last window or two (the rest
  // ended because of motion).
  void CloseRest(bool rollback) {
    if (!rest_.active) return;
    if (rollback) {
      const RestCheckpoint& c = rest_ckpt_[0];
      if (!c.valid) {
        rest_.active = false;
        return;
      }
      rest_ = c.acc;
      rest_fit_ = c.fit;
      rest_buf_.Truncate(c.buf_n, c.buf_t1);
    }
    rest_.active = false;
    if (rest_.n < static_cast<long long>(o_.allan.min_samples) ||
        rest_.t_end - rest_.t_start < o_.detector.min_duration_s ||
        !(rest_buf_.t1 > rest_buf_.t0)) {
      return;
    }
    // Only rests at a stable temperature can serve a plateau.
    const double n = static_cast<double>(rest_.n);  // rows in the fit, as rest_
    const auto& f = rest_fit_;
    const double den = n * f[2] - f[0] * f[0];
    const double slope = den > 0 ? (n * f[3] - f[0] * f[1]) / den : 0;
    if (std::abs(slope) * 60 > o_.plateau.max_rate_c_per_min) return;
    const PoseStats stats = rest_.Stats(has_temp_);
    // Keep the longest rest of each visit (rests within merge_tolerance_c of
    // the visit's first); its Allan deviation is computed when the visit ends.
    if (!rest_visit_.have ||
        std::abs(stats.temp_c - rest_visit_.temp) > o_.plateau.merge_tolerance_c) {
      FinishVisit();
      rest_visit_.have = true;
      rest_visit_.temp = stats.temp_c;
    }
    if (stats.n_samples > rest_visit_.best.n_samples) {
      rest_visit_.best = stats;
      std::swap(rest_visit_.buf, rest_buf_);
    }
  }

  // `two_threads`: see AllanBuffer::Compute.
  void FinishVisit(bool two_threads = false) {
    if (rest_visit_.have && rest_visit_.best.n_samples > 0) {
      RunRecord rec;
      rec.stats = rest_visit_.best;
      rec.is_static = true;
      // Computed here, on the buffer that is then reused: the number of
      // sample buffers alive (so the peak memory) does not depend on timing.
      rec.noise = rest_visit_.buf.Compute(o_.allan, two_threads);
      rests_.push_back(std::move(rec));
    }
    rest_visit_.have = false;
    rest_visit_.best = PoseStats{};
  }

  std::vector<RunRecord>& rests() { return rests_; }

 private:
  const IngestOptions& o_;
  bool has_temp_ = false;
  // Trailing-window variance of the accelerometer and the gyroscope.
  std::optional<StridedMovingVariance6> mv_;
  // Both sensors quiet over the last window ended (false until a window is
  // full after a reset).
  bool stride_quiet_ = false;
  struct RestChannel {
    LogHistogram hist;
    double floor2 = 0;
    double limit2 = 0;          // factor^2 floor2 when floor2 > 0, else 0
    long long until_floor = 0;  // values until the floor is next computed
  };
  struct RestCheckpoint {
    bool valid = false;
    RunAcc acc;
    std::array<double, 4> fit{};
    size_t buf_n = 0;
    double buf_t1 = 0;
  };
  struct RestVisit {
    explicit RestVisit(size_t allan_cap) : buf(allan_cap) {}
    bool have = false;
    double temp = 0;
    PoseStats best;
    AllanBuffer buf;
  };
  std::array<RestChannel, 2> rest_ch_;
  RestVisit rest_visit_;
  size_t rest_phase_ = 0;                    // rest_.n % rest_window_
  std::array<RestCheckpoint, 2> rest_ckpt_;  // [0] older, [1] newer
  RunAcc rest_;
  // The rest's first time (rest_.t_start) and temperature, side by side:
  // rest_.t_start sits beside t_end, stored on every row, and a 16-byte load
  // of the two would wait for that store.
  double rest_t0_ = 0, rest_temp0_ = 0;
  std::array<double, 4> rest_fit_{};  // sum dt, sum dT, sum dt^2, sum dt dT (n: rest_.n)
  AllanBuffer rest_buf_;
  std::vector<RunRecord> rests_;
  size_t rest_window_ = 1;
};

// The RestTracker of a Processor, when enabled. An Interrupt() with no
// Track() since the previous one does nothing in the tracker (a labelled row
// after a labelled row) and is not forwarded.
class RestFeed {
 public:
  void Enable(const IngestOptions& o, bool has_temp, size_t window, size_t allan_cap) {
    tracker_.emplace(o, has_temp, window, allan_cap);
  }
  bool enabled() const { return tracker_.has_value(); }
  [[gnu::always_inline]] void Track(const LogRow& row, double temp, bool eligible) {
    tracked_ = true;
    tracker_->Track(row.t, row.v, temp, eligible);
  }
  void Interrupt() {
    if (!tracked_) return;
    tracked_ = false;
    tracker_->Interrupt();
  }
  // Ends the last visit (its curves on two threads when `two_threads`).
  void Finish(bool two_threads) {
    if (tracker_) tracker_->FinishVisit(two_threads);
  }
  // Empty when not enabled.
  std::vector<RunRecord>& rests() { return tracker_ ? tracker_->rests() : none_; }

 private:
  std::optional<RestTracker> tracker_;
  std::vector<RunRecord> none_;
  bool tracked_ = false;  // a Track() since the last forwarded Interrupt()
};

class Processor {
 public:
  Processor(const IngestOptions& o, const std::optional<PosePlan>& plan, const Resolved& r)
      : o_(o), plan_(plan), r_(r), trace_(o.trace_bin_s, o.trace_max_bins), buf_(AllanCap(o)) {
    gap_limit_ = o.max_gap_periods / r.rate_hz;
    // A plan with known-angle rotations keeps the motion between pose runs
    // (its turns) as static detection does.
    rotation_motion_ = plan_ && !plan_->rotations.empty() && o.keep_motion;
    if (plan_) {
      for (const Pose& p : plan_->poses) {
        if (p.id < 0 || p.id > 1000000) continue;
        if (static_cast<size_t>(p.id) >= plan_kind_.size()) plan_kind_.resize(p.id + 1, 0);
        plan_kind_[p.id] = p.IsStatic() ? 2 : 1;
      }
    }
    const size_t window =
        static_cast<size_t>(std::max(3.0, std::round(o.detector.window_s * r.rate_hz)));
    if (r.detector) {
      StaticDetectorOptions d = o.detector;
      d.max_turn_rate = r.max_turn_rate;
      detector_.emplace(r.rate_hz, d);
    } else if (o.noise_from_rests) {
      rests_feed_.Enable(o, r.has_temp, window, AllanCap(o));
    }
  }

  // ---- passes and files
  void BeginPass(int pass) {
    pass_ = pass;
    skipped_before_ = 0;
    have_prev_ = false;
    have_ref_ = false;
    cand_n_ = 0;
    cur_ = RunAcc{};
    interval_ = 0;
    motion_active_ = false;
    if (pass == 2 && detector_) {
      StaticDetection found = detector_->Finish();
      intervals_ = std::move(found.intervals);
      noise_floor_ = found.noise_floor;
      threshold_ = found.threshold;
      turning_ = found.turning;
    }
  }
  // A new file continues the sweep: only a time gap breaks runs there.
  void BeginFile() { new_file_ = true; }
  // After the pass's last row: the reader's threads are idle, so the last
  // visit's noise curves may take two (unless a single thread was asked for).
  void EndPass() {
    Break();
    if (rests_feed_.enabled()) {
      rests_feed_.Finish(o_.threads != 1 && std::thread::hardware_concurrency() > 1);
    }
  }
  bool TwoPasses() const { return detector_.has_value(); }

  // ---- rows
  // The rows of a batch, in order. The common layout (one pass, pose and
  // temperature columns, rest tracking on) runs a copy of Row with those
  // settings as constants.
  void Rows(const RowBatch& batch, const Origin& origin) {
    if (!batch.skipped.empty() || skipped_before_ > 0) {
      RowsAroundSkipped(batch, origin);
      return;
    }
    if (pass_ == 1 && !detector_ && !rotation_motion_ && rests_feed_.enabled() && r_.has_pose &&
        r_.has_temp) {
      for (const LogRow& row : batch.rows) Row<true>(row, origin);
    } else {
      for (const LogRow& row : batch.rows) Row<false>(row, origin);
    }
  }

  // Rows for a batch with skipped lines: a skipped line between two rows of
  // one run is counted in the run (RunAcc::bad_rows); the lines after the
  // batch's last row precede the next batch's first.
  void RowsAroundSkipped(const RowBatch& batch, const Origin& origin) {
    size_t k = 0;
    for (size_t i = 0; i < batch.rows.size(); ++i) {
      for (; k < batch.skipped.size() && batch.skipped[k].rows_before <= i; ++k) ++skipped_before_;
      RowAfterSkipped(batch.rows[i], origin);
    }
    skipped_before_ += static_cast<long long>(batch.skipped.size() - k);
  }
  // Lines skipped since the last row (imu_tk pairs: RowAfterSkipped follows).
  void AddSkipped(long long lines) { skipped_before_ += lines; }
  // A row after the lines of AddSkipped: they are in its run when the row
  // continues the run of the row before them.
  void RowAfterSkipped(const LogRow& row, const Origin& origin) {
    const bool was_active = cur_.active;
    const int key = cur_.key;
    const double t_first = cur_.t_first_row;
    Row<false>(row, origin);
    // The same run still open (not closed, nor reopened by this row).
    if (was_active && cur_.active && cur_.key == key && cur_.t_first_row == t_first) {
      cur_.bad_rows += skipped_before_;
    }
    skipped_before_ = 0;
  }

  // One row. kCommon: the common layout of Rows, whatever the settings say.
  template <bool kCommon = false>
  [[gnu::always_inline]] void Row(const LogRow& row, const Origin& origin) {
    const bool counting = kCommon || pass_ == CountingPass();
    const bool has_pose = kCommon || r_.has_pose, has_temp = kCommon || r_.has_temp;
    const bool detector = !kCommon && detector_.has_value();
    const bool motion = detector || (!kCommon && rotation_motion_);
    const bool rests = kCommon || rests_feed_.enabled();
    const bool pass1 = kCommon || pass_ == 1;
    if (counting) ++rows_read_;
    if (have_prev_) {
      if (!(row.t > prev_t_)) TimeError(row, origin);
      const double dt = row.t - prev_t_;
      if (dt > gap_limit_) {
        if (counting) {
          ++gaps_;
          longest_gap_ = std::max(longest_gap_, dt);
        }
        Break();
      } else if (counting) {
        period_sum_ += dt;
        ++period_n_;
      }
    } else if (counting && !have_first_t_) {
      first_t_ = row.t;
      have_first_t_ = true;
    }
    prev_t_ = row.t;
    have_prev_ = true;
    new_file_ = false;
    if (counting) last_t_ = row.t;

    int pose = -1;
    if (has_pose) {
      pose = row.pose;
      if (pose >= 0 && plan_ &&
          (static_cast<size_t>(pose) >= plan_kind_.size() || plan_kind_[pose] == 0)) {
        PoseError(row, origin);
      }
    }
    double temp = 0;
    bool glitch = false;
    if (has_temp) {
      temp = r_.temp_raw ? r_.profile->temperature.ToCelsius(row.temp_c) : row.temp_c;
      glitch = Glitch(temp, row.t);
      if (!glitch && pass1) {
        if (r_.has_chamber) {
          trace_.Add(row.t, temp, row.chamber_c);
        } else {
          trace_.Add(row.t, temp);
        }
      }
    }
    if (detector && pass1) {
      detector_->Add(row.t, row.v.data(), row.v.data() + 3);
      return;
    }
    bool saturated = false;
    if (r_.saturation) saturated = AtOrBeyond(row.v, r_.lo, r_.hi);
    int key = pose;
    if (detector) {
      while (interval_ < intervals_.size() && intervals_[interval_].t_end_s < row.t) ++interval_;
      key = (interval_ < intervals_.size() && intervals_[interval_].t_start_s <= row.t)
                ? static_cast<int>(interval_)
                : -1;
    }
    if (rests) {
      if (key < 0) {
        rests_feed_.Track(row, temp, !glitch && !saturated);
      } else {
        rests_feed_.Interrupt();
      }
    }
    if (o_.plateau.ramp_split_runs && has_temp && !glitch && key >= 0 && cur_.active &&
        key == cur_.key) {
      SplitAtRampBinEdge(key, pose, row.t, temp);
    }
    // (Nothing changes for a row outside runs after one outside runs.)
    if (cur_.active ? key != cur_.key : key >= 0) {
      const bool leaving = cur_.active && cur_.key >= 0;
      CloseRun();
      if (motion && leaving && key < 0) StartMotion();
      if (key >= 0) OpenRun(key, pose, row.t);
    }
    if (key < 0) {
      ++rejected_[kMoving];
      if (motion && motion_active_) AddMotion(row, saturated);
      return;
    }
    if (motion && motion_active_) FinishMotion(row, saturated);
    if (glitch) {
      ++rejected_[kTempGlitch];
      return;
    }
    if (saturated) {
      ++rejected_[kSaturated];
      return;
    }
    if (o_.settle_s > 0 && row.t - cur_.t_first_row < o_.settle_s) {
      ++rejected_[kSettling];
      return;
    }
    double d[6];
    cur_.Add(row, temp, d);
    if (cur_.is_static) buf_.Add(row.t, d);
    if (r_.clip_check) extremes_.Add(row.v, r_.quantum);
  }

  // ---- results
  // imu_tk rows without a partner (the counting pass): read and rejected.
  void AddUnmatched(long long rows) {
    rejected_[kUnmatched] += rows;
    rows_read_ += rows;
  }
  // After the last pass.
  PassResults TakeResults() {
    PassResults res;
    res.trace = std::move(trace_);
    res.runs = std::move(runs_);
    res.rests = std::move(rests_feed_.rests());
    res.motion = std::move(motion_);
    res.rejected = rejected_;
    res.rows_read = rows_read_;
    res.gaps = gaps_;
    res.longest_gap = longest_gap_;
    res.first_t = first_t_;
    res.last_t = last_t_;
    res.mean_rate =
        period_n_ > 0 && period_sum_ > 0 ? static_cast<double>(period_n_) / period_sum_ : 0;
    res.intervals_found = intervals_.size();
    res.intervals_turning = turning_;
    res.noise_floor = noise_floor_;
    res.threshold = threshold_;
    res.motion_dropped = motion_dropped_;
    res.motion_capped = motion_capped_;
    return res;
  }

 private:
  int CountingPass() const { return TwoPasses() ? 2 : 1; }

  [[noreturn]] void TimeError(const LogRow& row, const Origin& origin) const {
    const std::string now = FormatDouble(row.t), before = FormatDouble(prev_t_);
    if (new_file_) {
      origin.reader->ThrowAt(*origin.batch, row, Field::kT,
                             "file starts at t = " + now +
                                 " s, not after the end of the previous file (t = " + before +
                                 " s)",
                             "pass the logs of a sweep in time order");
    }
    origin.reader->ThrowAt(*origin.batch, row, Field::kT,
                           "time does not increase: t = " + now + " s after t = " + before + " s",
                           "t must be monotonic (seconds); sort the log or remove duplicated rows");
  }

  [[noreturn]] void PoseError(const LogRow& row, const Origin& origin) const {
    int lo = std::numeric_limits<int>::max(), hi = -1;
    for (const Pose& p : plan_->poses) {
      lo = std::min(lo, p.id);
      hi = std::max(hi, p.id);
    }
    origin.reader->ThrowAt(*origin.batch, row, Field::kPose,
                           "pose id " + std::to_string(row.pose) +
                               " is not in the pose plan (its ids are " + std::to_string(lo) +
                               ".." + std::to_string(hi) + ", " +
                               std::to_string(plan_->poses.size()) + " poses)",
                           "pass the pose plan the log was recorded with (--plan)");
  }

  bool Glitch(double temp, double t) {
    if (!(temp >= o_.temp_min_c && temp <= o_.temp_max_c)) return true;
    if (!have_ref_) {
      have_ref_ = true;
      ref_temp_ = temp;
      ref_t_ = t;
      return false;
    }
    if (std::abs(temp - ref_temp_) <=
        o_.max_temp_step_c + o_.max_temp_rate_c_per_s * (t - ref_t_)) {
      ref_temp_ = temp;
      ref_t_ = t;
      cand_n_ = 0;
      return false;
    }
    if (cand_n_ > 0 && std::abs(temp - cand_temp_) <=
                           o_.max_temp_step_c + o_.max_temp_rate_c_per_s * (t - cand_t_)) {
      ++cand_n_;
    } else {
      cand_n_ = 1;
    }
    cand_temp_ = temp;
    cand_t_ = t;
    if (cand_n_ >= o_.temp_glitch_reanchor_rows) {
      ref_temp_ = temp;
      ref_t_ = t;
      cand_n_ = 0;
      return false;
    }
    return true;
  }

  void Break() {
    if (pass_ == 1 && detector_) detector_->Break();
    if (rests_feed_.enabled()) rests_feed_.Interrupt();
    CloseRun();
    motion_active_ = false;
    cur_.active = false;
  }

  // PlateauOptions::ramp_split_runs: ends the open run and starts one of the
  // same key when temp_c lies beyond the run's ramp bin by more than a
  // quarter of its width (the bin of the run's first row with a
  // temperature). The settling time still counts from the first run.
  void SplitAtRampBinEdge(int key, int pose, double t, double temp_c) {
    const PlateauOptions& p = o_.plateau;
    const double w = p.ramp_bin_c;  // > 0 (CheckOptions)
    if (std::isnan(run_bin_lo_)) {
      run_bin_lo_ = p.ramp_origin_c + std::floor((temp_c - p.ramp_origin_c) / w) * w;
      return;
    }
    if (temp_c >= run_bin_lo_ - 0.25 * w && temp_c <= run_bin_lo_ + 1.25 * w) return;
    const double t_first_row = cur_.t_first_row;
    CloseRun();
    OpenRun(key, pose, t);
    cur_.t_first_row = t_first_row;
    run_bin_lo_ = p.ramp_origin_c + std::floor((temp_c - p.ramp_origin_c) / w) * w;
  }

  void OpenRun(int key, int pose, double t) {
    run_bin_lo_ = std::numeric_limits<double>::quiet_NaN();
    cur_ = RunAcc{};
    cur_.active = true;
    cur_.key = key;
    cur_.pose = detector_ ? -1 : pose;
    cur_.t_first_row = t;
    cur_.is_static = detector_ || !plan_ || plan_kind_[pose] == 2;
    buf_.Clear();
    extremes_ = RunExtremes{};
  }

  void CloseRun() {
    if (!cur_.active) return;
    RunAcc& c = cur_;
    c.active = false;
    last_closed_stored_ = false;
    if (c.n == 0 || pass_ != CountingPass()) {
      pending_motion_.reset();
      return;
    }
    if (c.n < o_.min_run_samples || c.t_end - c.t_start < o_.min_run_s) {
      rejected_[kShortRun] += c.n;
      pending_motion_.reset();
      return;
    }
    RunRecord rec;
    rec.stats = c.Stats(r_.has_temp);
    rec.extremes = extremes_;
    rec.temp_min = c.temp_min;
    rec.temp_max = c.temp_max;
    rec.is_static = c.is_static;
    if (c.is_static && buf_.points >= o_.allan.min_samples && buf_.t1 > buf_.t0 &&
        run_visits_.Wants(rec.stats.temp_c, static_cast<long long>(buf_.n),
                          o_.plateau.merge_tolerance_c)) {
      rec.noise = buf_.Compute(o_.allan);
    }
    runs_.push_back(std::move(rec));
    last_closed_stored_ = true;
    if (pending_motion_) {
      pending_motion_->to_run = runs_.size() - 1;
      motion_samples_ += static_cast<long long>(pending_motion_->segment.t_s.size());
      if (static_cast<size_t>(motion_samples_) > o_.max_motion_samples) {
        motion_capped_ = true;
      } else {
        motion_.push_back(std::move(*pending_motion_));
      }
      pending_motion_.reset();
    }
  }

  // ---- motion segments (detector mode, pass 2)
  void StartMotion() {
    if (!o_.keep_motion || !last_closed_stored_ || motion_capped_) return;
    motion_active_ = true;
    motion_bad_ = false;
    motion_from_ = runs_.size() - 1;
    seg_ = MotionSegment{};
    seg_.t_s.push_back(cur_.last_t);
    for (int i = 0; i < 3; ++i) seg_.gyro[i].push_back(cur_.last_gyro[i]);
  }
  void AddMotion(const LogRow& row, bool saturated) {
    motion_bad_ |= saturated;
    seg_.t_s.push_back(row.t);
    for (int i = 0; i < 3; ++i) seg_.gyro[i].push_back(row.v[3 + i]);
  }
  void FinishMotion(const LogRow& row, bool saturated) {
    motion_active_ = false;
    AddMotion(row, saturated);
    if (motion_bad_) {
      ++motion_dropped_;
      return;
    }
    // Kept once the run just opened closes and is stored (CloseRun).
    MotionRecord m;
    m.from_run = motion_from_;
    m.segment = std::move(seg_);
    pending_motion_ = std::move(m);
  }

  const IngestOptions& o_;
  const std::optional<PosePlan>& plan_;
  const Resolved& r_;
  std::vector<uint8_t> plan_kind_;  // per pose id: 0 absent, 1 moving pose, 2 static
  bool rotation_motion_ = false;    // keep motion segments in pose-column mode
  int pass_ = 1;
  double gap_limit_ = 0;
  bool have_prev_ = false, new_file_ = true;
  double prev_t_ = 0;
  bool have_first_t_ = false;
  double first_t_ = 0, last_t_ = 0;
  double period_sum_ = 0;
  long long period_n_ = 0;
  long long rows_read_ = 0, gaps_ = 0;
  double longest_gap_ = 0;
  // Temperature glitch state.
  bool have_ref_ = false;
  double ref_temp_ = 0, ref_t_ = 0, cand_temp_ = 0, cand_t_ = 0;
  int cand_n_ = 0;
  TemperatureTrace trace_;
  std::array<long long, kNumReasons> rejected_{};
  RunAcc cur_;
  long long skipped_before_ = 0;  // skipped lines since the last row
  AllanBuffer buf_;
  RunExtremes extremes_;  // of the open run (IngestOptions::detect_clipping)
  VisitTracker run_visits_;
  std::vector<RunRecord> runs_;
  // Lower edge of the open run's ramp bin [deg C] (ramp_split_runs), NaN
  // before its first row with a temperature.
  double run_bin_lo_ = std::numeric_limits<double>::quiet_NaN();
  bool last_closed_stored_ = false;
  RestFeed rests_feed_;
  // Detector.
  std::optional<StaticDetector> detector_;
  std::vector<StaticInterval> intervals_;
  size_t interval_ = 0;
  double noise_floor_ = 0, threshold_ = 0;
  int turning_ = 0;
  // Motion.
  bool motion_active_ = false, motion_bad_ = false, motion_capped_ = false;
  size_t motion_from_ = 0;
  MotionSegment seg_;
  std::optional<MotionRecord> pending_motion_;
  std::vector<MotionRecord> motion_;
  long long motion_dropped_ = 0, motion_samples_ = 0;
};

// ------------------------------------------------------------ passes
// Reports progress to IngestOptions::progress, at most every
// progress_interval_s.
class ProgressReporter {
 public:
  ProgressReporter(const IngestOptions& o, const std::vector<std::string>& logs, int passes,
                   std::chrono::steady_clock::time_point t_begin)
      : o_(o), logs_(logs), passes_(passes), t_begin_(t_begin), last_(t_begin) {}

  long long bytes_before = 0;  // bytes of this pass's files before the current one
  long long total_bytes = 0;   // bytes of all files (known once pass 1 opened them)

  void Report(int pass, size_t file_index, const LogReader& reader, long long rows) {
    if (!o_.progress) return;
    const auto now = std::chrono::steady_clock::now();
    if (std::chrono::duration<double>(now - last_).count() < o_.progress_interval_s) return;
    last_ = now;
    IngestProgress p;
    p.pass = pass;
    p.passes = passes_;
    p.file_index = static_cast<int>(file_index);
    p.file_count = static_cast<int>(logs_.size());
    p.file = logs_[file_index];
    p.bytes_done = bytes_before + reader.BytesConsumed();
    p.bytes_total = total_bytes;
    p.rows = rows;
    p.elapsed_s = std::chrono::duration<double>(now - t_begin_).count();
    const double done_all = static_cast<double>(p.bytes_done) +
                            static_cast<double>(pass - 1) * static_cast<double>(total_bytes);
    p.mb_per_s = p.elapsed_s > 0 ? done_all / 1e6 / p.elapsed_s : 0;
    const double left = static_cast<double>(passes_) * static_cast<double>(total_bytes) - done_all;
    p.eta_s = p.mb_per_s > 0 ? left / 1e6 / p.mb_per_s : 0;
    o_.progress(p);
  }

 private:
  const IngestOptions& o_;
  const std::vector<std::string>& logs_;
  int passes_;
  std::chrono::steady_clock::time_point t_begin_, last_;
};

// One file of an imu_tk pair, row by row, each row's time checked once.
class PairFile {
 public:
  PairFile(const std::string& path, const LogReaderOptions& ro, BadRowTally* bad)
      : reader_(path, ro), bad_(bad) {
    NextBatch();
    SkipEmpty();
  }
  const LogReader& reader() const { return reader_; }
  const RowBatch* batch() const { return batch_; }
  bool done() const { return batch_ == nullptr; }
  // The current row, its time checked against the previous row's.
  const LogRow& Row() {
    const LogRow& row = batch_->rows[i_];
    if (!checked_) {
      if (!(row.t > t_prev_)) {
        reader_.ThrowAt(*batch_, row, Field::kT,
                        "time does not increase: t = " + FormatDouble(row.t) +
                            " s after t = " + FormatDouble(t_prev_) + " s",
                        "t must be monotonic (seconds)");
      }
      t_prev_ = row.t;
      checked_ = true;
    }
    return row;
  }
  void Advance() {
    checked_ = false;
    if (++i_ < batch_->rows.size()) return;
    NextBatch();
    SkipEmpty();
  }
  // The lines skipped before the current row since the last call.
  long long TakeSkipped() {
    if (batch_) {
      for (; k_ < batch_->skipped.size() && batch_->skipped[k_].rows_before <= i_; ++k_) ++skipped_;
    }
    return std::exchange(skipped_, 0);
  }

 private:
  void NextBatch() {
    if (batch_) skipped_ += static_cast<long long>(batch_->skipped.size() - k_);
    batch_ = reader_.Next();
    i_ = 0;
    k_ = 0;
    if (batch_) bad_->Add(reader_, *batch_);
  }
  void SkipEmpty() {
    while (batch_ && batch_->rows.empty()) NextBatch();
  }
  LogReader reader_;
  BadRowTally* bad_;
  const RowBatch* batch_ = nullptr;
  size_t i_ = 0;
  size_t k_ = 0;           // skipped lines of batch_ counted in skipped_
  long long skipped_ = 0;  // skipped lines not yet taken
  double t_prev_ = -std::numeric_limits<double>::infinity();
  bool checked_ = false;
};

// The passes over the rows (two with the static detector): the files in
// order, or the imu_tk pair merged on equal timestamps.
class Passes {
 public:
  Passes(const IngestOptions& o, const std::vector<std::string>& logs, const ResolvedInputs& in,
         Processor* proc, std::chrono::steady_clock::time_point t_begin)
      : o_(o),
        logs_(logs),
        in_(in),
        proc_(*proc),
        passes_(proc->TwoPasses() ? 2 : 1),
        progress_(o, logs, passes_, t_begin),
        metadata_(in.first.metadata),
        sizes_(logs.size(), 0),
        bad_(o.bad_rows == BadLines::kSkip ? o.max_bad_rows : 0) {}

  void Run() {
    for (int pass = 1; pass <= passes_; ++pass) {
      proc_.BeginPass(pass);
      bad_.Reset();
      progress_.bytes_before = 0;
      if (in_.imu_tk) {
        MergePair(pass);
      } else {
        ReadFiles(pass);
      }
      proc_.EndPass();
    }
  }

  int passes() const { return passes_; }
  // The data lines that were not rows (of the last pass: each reads the same).
  const BadRowTally& bad_rows() const { return bad_; }
  // The first file's metadata, plus keys only later files have.
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  long long bytes() const {
    long long total = 0;
    for (long long s : sizes_) total += s;
    return total;
  }

 private:
  void ReadFiles(int pass) {
    long long rows = 0;
    for (size_t f = 0; f < logs_.size(); ++f) {
      LogReader reader(logs_[f], ReaderOptions(o_, in_.mappings[f]));
      const LogHeader& h = reader.header();
      if (pass == 1) {
        sizes_[f] = h.file_bytes;
        progress_.total_bytes = bytes();
        if (f > 0) CheckLaterFile(h);
      }
      proc_.BeginFile();
      while (const RowBatch* b = reader.Next()) {
        bad_.Add(reader, *b);
        proc_.Rows(*b, Origin{&reader, b});
        rows += static_cast<long long>(b->rows.size());
        progress_.Report(pass, f, reader, rows);
      }
      progress_.bytes_before += h.file_bytes;
    }
  }

  // A later file of a sweep must match the first's unit and columns; it adds
  // its metadata keys the first lacks.
  void CheckLaterFile(const LogHeader& h) {
    const LogHeader& first = in_.first;
    for (const char* key :
         {"unit", "sensor", "accel_unit", "gyro_unit", "temp_unit", "rate_hz", "gravity_mps2"}) {
      const std::string* a = Meta(first.metadata, key);
      const std::string* b = Meta(h.metadata, key);
      if (a && b && *a != *b) {
        ThrowInput({h.path, 0, 0},
                   std::string("metadata '") + key + "' is '" + *b + "' here but '" + *a + "' in " +
                       first.path,
                   "the files of one sweep must come from one unit and configuration");
      }
    }
    for (const auto& [k, v] : h.metadata) metadata_.emplace(k, v);
    const bool pose = h.Has(Field::kPose), temp = h.Has(Field::kTempC);
    if ((pose != first.Has(Field::kPose) && o_.detect_static != DetectStatic::kOn) ||
        temp != first.Has(Field::kTempC) ||
        h.Has(Field::kChamberC) != first.Has(Field::kChamberC)) {
      ThrowInput({h.path, h.header_line, 1},
                 "columns differ from the first file " + first.path +
                     " (pose, temp_c and chamber_c must be present in all files or none)",
                 "pass files of one recording setup");
    }
  }

  // imu_tk: a row of each file with timestamps within merge_tolerance_s is
  // one row (accelerometer, gyroscope); a row without a partner is
  // "unmatched_timestamp".
  void MergePair(int pass) {
    PairFile acc(logs_[0], ReaderOptions(o_, in_.mappings[0]), &bad_);
    PairFile gyr(logs_[in_.ulog ? 0 : 1], ReaderOptions(o_, in_.mappings[1]), &bad_);
    sizes_[0] = acc.reader().header().file_bytes;
    if (!in_.ulog) sizes_[1] = gyr.reader().header().file_bytes;
    progress_.total_bytes = bytes();
    proc_.BeginFile();
    long long rows = 0, unmatched = 0;
    while (!acc.done() && !gyr.done()) {
      const LogRow& ra = acc.Row();
      const LogRow& rg = gyr.Row();
      if (std::abs(ra.t - rg.t) <= o_.merge_tolerance_s) {
        LogRow m = ra;
        m.v[3] = rg.v[3];
        m.v[4] = rg.v[4];
        m.v[5] = rg.v[5];
        proc_.AddSkipped(acc.TakeSkipped() + gyr.TakeSkipped());
        proc_.RowAfterSkipped(m, Origin{&acc.reader(), acc.batch()});
        ++rows;
        acc.Advance();
        gyr.Advance();
      } else if (ra.t < rg.t) {
        ++unmatched;
        acc.Advance();
      } else {
        ++unmatched;
        gyr.Advance();
      }
      if ((rows & 0xffff) == 0) progress_.Report(pass, 0, acc.reader(), rows);
    }
    for (PairFile* rest : {&acc, &gyr}) {
      for (; !rest->done(); rest->Advance()) {
        rest->Row();
        ++unmatched;
      }
    }
    if (pass == passes_) proc_.AddUnmatched(unmatched);
    progress_.bytes_before = progress_.total_bytes;
  }

  const IngestOptions& o_;
  const std::vector<std::string>& logs_;
  const ResolvedInputs& in_;
  Processor& proc_;
  int passes_;
  ProgressReporter progress_;
  std::map<std::string, std::string> metadata_;
  std::vector<long long> sizes_;  // bytes on disk per file
  BadRowTally bad_;
};

// ------------------------------------------------------------ artifact
PlateausArtifact BuildArtifact(const IngestOptions& o, const std::vector<std::string>& logs,
                               const ResolvedInputs& in, const Passes& passes,
                               const PassResults& res, AssembledPlateaus* plateaus) {
  PlateausArtifact a;
  a.plateaus = std::move(plateaus->plateaus);
  const auto& metadata = passes.metadata();
  a.unit_id = !o.unit_id.empty()       ? o.unit_id
              : Meta(metadata, "unit") ? *Meta(metadata, "unit")
                                       : Stem(logs[0]);
  a.sensor_profile = in.r.profile ? in.r.profile->name : "";
  a.metadata = metadata;
  a.units = in.r.units;
  a.gravity_mps2 = in.r.gravity;
  a.device_ids = in.device_ids;
  a.imu_instance = in.imu_instance;
  if (in.plan) a.plan = *in.plan;
  res.trace.Decimate(o.trace_points, &a.trace_t_s, &a.trace_temp_c, &a.trace_chamber_c);
  a.summary.files = logs;
  a.summary.rows_read = res.rows_read;
  a.summary.rows_used = plateaus->rows_used;
  for (int k = 0; k < kNumReasons; ++k) {
    if (res.rejected[k] > 0) a.summary.rejected[ReasonName(k)] = res.rejected[k];
  }
  a.summary.duration_s = res.last_t - res.first_t;
  a.summary.rate_hz = res.mean_rate > 0 ? res.mean_rate : in.r.rate_hz;
  a.summary.notes = in.notes;
  const BadRowTally& bad = passes.bad_rows();
  for (int k = 0; k < kNumBadLineReasons; ++k) {
    if (bad.counts()[k] > 0) {
      a.summary.bad_rows[BadLineReasonName(static_cast<BadLineReason>(k))] = bad.counts()[k];
    }
  }
  a.summary.bad_rows_listed = bad.listed();
  a.summary.excluded_poses = plateaus->excluded;

  // Accounting must close: every row is used or rejected for a reason.
  long long rej_total = 0;
  for (const auto& [k, v] : a.summary.rejected) rej_total += v;
  if (a.summary.rows_used + rej_total != a.summary.rows_read) {
    throw Error(ErrorKind::kInternal,
                "row accounting does not close: " + std::to_string(a.summary.rows_read) +
                    " read, " + std::to_string(a.summary.rows_used) + " used, " +
                    std::to_string(rej_total) + " rejected");
  }
  return a;
}

IngestStageSummary Summarize(const PlateausArtifact& a, const ResolvedInputs& in,
                             const Passes& passes, const PassResults& res,
                             const AssembledPlateaus& plateaus,
                             std::chrono::steady_clock::time_point t_begin) {
  IngestStageSummary s;
  s.files = a.summary.files;
  s.bytes = passes.bytes();
  s.passes = passes.passes();
  s.rows_read = a.summary.rows_read;
  s.rows_used = a.summary.rows_used;
  s.rejected = a.summary.rejected;
  s.segmentation = plateaus.ramp_bins ? Segmentation::kRampBins
                   : in.r.detector    ? Segmentation::kStaticDetector
                                      : Segmentation::kPoseColumn;
  s.plateaus = static_cast<int>(a.plateaus.size());
  for (const Plateau& p : a.plateaus) s.pose_runs += static_cast<int>(p.poses.size());
  s.static_intervals = static_cast<int>(res.intervals_found);
  s.turning_intervals = res.intervals_turning;
  s.motion_segments = plateaus.motion_kept;
  s.noise_plateaus = plateaus.noise_plateaus;
  s.noise_rows = plateaus.noise_rows;
  s.noise_rows_labelled_moving = plateaus.noise_rows_labelled_moving;
  s.detector_noise_floor = res.noise_floor;
  s.detector_threshold = res.threshold;
  s.time_gaps = res.gaps;
  s.longest_gap_s = res.longest_gap;
  s.gravity_mps2 = in.r.gravity;
  s.gravity_source = in.r.gravity_source;
  s.profile = a.sensor_profile;
  s.rate_hz = a.summary.rate_hz;
  s.notes = a.summary.notes;
  s.bad_rows = a.summary.bad_rows;
  s.bad_rows_listed = a.summary.bad_rows_listed;
  s.excluded_poses = a.summary.excluded_poses;
  s.pose_check = in.r.pose_check_state;
  s.pose_check_unresolved = in.r.pose_check_unresolved;
  s.clip_check = in.r.clip_check_state;
  s.warnings = passes.bad_rows().cut_notes();
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_begin).count();
  s.mb_per_s = s.seconds > 0 ? static_cast<double>(s.bytes) * s.passes / 1e6 / s.seconds : 0;
  return s;
}

}  // namespace

const char* SegmentationName(Segmentation segmentation) {
  switch (segmentation) {
    case Segmentation::kPoseColumn:
      return "pose column";
    case Segmentation::kStaticDetector:
      return "static detector";
    case Segmentation::kRampBins:
      return "ramp bins";
  }
  return "";
}

std::string IngestStageSummary::BriefReport() const {
  std::string s =
      "ingest: " + std::to_string(files.size()) + (files.size() == 1 ? " file, " : " files, ") +
      Human(static_cast<double>(rows_read)) + " rows (" + Human(static_cast<double>(rows_used)) +
      " used), " + std::to_string(plateaus) + (plateaus == 1 ? " plateau, " : " plateaus, ") +
      std::to_string(pose_runs) + " poses";
  if (segmentation == Segmentation::kStaticDetector) {
    s += " (" + std::to_string(static_intervals) + " static intervals detected)";
  }
  std::string rej;
  for (const auto& [k, v] : rejected) {
    if (v > 0) rej += (rej.empty() ? "" : ", ") + k + " " + Human(static_cast<double>(v));
  }
  if (!rej.empty()) s += "; rejected: " + rej;
  if (noise_rows_labelled_moving > 0) {
    s += " (of which " + Human(static_cast<double>(noise_rows_labelled_moving)) +
         " static, used for the noise statistics)";
  }
  if (time_gaps > 0) s += "; " + std::to_string(time_gaps) + " time gaps";
  if (!bad_rows.empty()) s += "; bad lines: " + BadRowsText(bad_rows, bad_rows_listed);
  if (!excluded_poses.empty()) s += "; left out: " + ExcludedPosesText(excluded_poses);
  // A plan and a pose column, but the check could not run: say so here too.
  if (pose_check_unresolved) s += "; pose labels not checked " + pose_check.substr(4);
  s += "; " + Human(static_cast<double>(bytes)) + "B in " + Fixed(seconds, 2) + " s (" +
       Fixed(mb_per_s, 0) + " MB/s)";
  return s;
}

std::string IngestStageSummary::FullReport() const {
  std::ostringstream s;
  s << "Ingest summary\n";
  for (const auto& f : files) s << "  file            " << f << "\n";
  s << "  bytes           " << bytes << " (" << passes << (passes == 1 ? " pass" : " passes")
    << ")\n";
  s << "  rows read       " << rows_read << "\n";
  s << "  rows used       " << rows_used << "\n";
  for (const auto& [k, v] : rejected) s << "  rejected        " << k << ": " << v << "\n";
  s << "  segmentation    " << SegmentationName(segmentation) << "\n";
  if (segmentation == Segmentation::kStaticDetector) {
    s << "  static intervals " << static_intervals << " (noise floor " << detector_noise_floor
      << ", threshold " << detector_threshold << ")\n";
    s << "  turning          " << turning_intervals << " quiet intervals (motion)\n";
    s << "  motion segments " << motion_segments << "\n";
  }
  s << "  plateaus        " << plateaus << "\n";
  s << "  pose runs       " << pose_runs << "\n";
  s << "  noise intervals " << noise_plateaus << " plateaus, " << noise_rows << " rows ("
    << noise_rows_labelled_moving << " of them labelled moving, pose -1)\n";
  s << "  time gaps       " << time_gaps << " (longest " << longest_gap_s << " s)\n";
  s << "  rate            " << rate_hz << " Hz\n";
  s << "  gravity         " << FormatDouble(gravity_mps2) << " m/s^2 (" << gravity_source << ")\n";
  s << "  profile         " << (profile.empty() ? "(none)" : profile) << "\n";
  s << "  time            " << seconds << " s, " << mb_per_s << " MB/s\n";
  for (const auto& [k, v] : bad_rows) s << "  bad lines       " << k << ": " << v << "\n";
  for (const BadRow& b : bad_rows_listed) {
    s << "  bad line        " << b.file << ":" << b.line << ":" << b.column << ": " << b.reason
      << ": " << b.message << "\n";
  }
  s << "  pose-label check " << pose_check << "\n";
  s << "  clip detection  " << clip_check << "\n";
  for (const ExcludedPose& e : excluded_poses) {
    s << "  left out        " << ExcludedPoseText(e) << "\n";
  }
  for (const auto& n : notes) s << "  note            " << n << "\n";
  return s.str();
}

PlateausArtifact Ingest(const IngestOptions& o, const std::vector<std::string>& logs,
                        const std::string& plan_path, IngestStageSummary* summary_out) {
  const auto t_begin = std::chrono::steady_clock::now();
  ResolvedInputs in = ResolveInputs(o, logs, plan_path);
  Processor proc(o, in.plan, in.r);
  Passes passes(o, logs, in, &proc, t_begin);
  passes.Run();
  for (const std::string& n : passes.bad_rows().cut_notes()) in.notes.push_back(n);
  PassResults res = proc.TakeResults();
  AssembledPlateaus plateaus = AssemblePlateaus(o, logs, &in, &res);
  if (res.intervals_turning > 0) {
    in.notes.push_back(std::to_string(res.intervals_turning) +
                       " quiet intervals turned (gyroscope mean more than " +
                       FormatDouble(o.max_static_rate_dps) +
                       " deg/s from the resting level: rate-table spins) and count as motion");
  }
  if (res.gaps > 0) {
    in.notes.push_back(std::to_string(res.gaps) + " time gaps longer than " +
                       FormatDouble(o.max_gap_periods) + " sample periods (longest " +
                       Fixed(res.longest_gap, 3) + " s); runs were split at the gaps");
  }
  PlateausArtifact a = BuildArtifact(o, logs, in, passes, res, &plateaus);
  if (summary_out) *summary_out = Summarize(a, in, passes, res, plateaus, t_begin);
  return a;
}

}  // namespace chambercal::ingest
