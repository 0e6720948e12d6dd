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

#include "core/error.h"
#include "core/gravity.h"
#include "core/pose_plan.h"
#include "core/profile.h"
#include "core/text_util.h"
#include "ingest/large_buffer.h"

namespace chambercal::ingest {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Rejection reasons (keys of IngestSummary::rejected).
enum Reason : int {
  kMoving = 0,
  kSaturated,
  kTempGlitch,
  kSettling,
  kShortRun,
  kOutsidePlateau,
  kUnmatched,
  kNumReasons
};
const char* ReasonName(int r) {
  static const char* kNames[kNumReasons] = {
      "moving",    "saturated",       "temp_glitch",        "settling",
      "short_run", "outside_plateau", "unmatched_timestamp"};
  return kNames[r];
}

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

std::string Fixed(double v, int digits) {
  char buf[48];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

// Where a row came from, for error messages.
struct Origin {
  const LogReader* reader = nullptr;
  const RowBatch* batch = nullptr;
};

// A closed settled run (pose run or static interval).
struct RunRecord {
  PoseStats stats;
  double temp_min = 0, temp_max = 0;
  bool is_static = false;
  std::optional<NoiseStats> noise;
};

// A motion segment between two stored runs.
struct MotionRecord {
  size_t from_run = 0, to_run = 0;
  MotionSegment segment;
};

// Options resolved from the first file's metadata.
struct Resolved {
  bool has_pose = false, has_temp = false, has_chamber = false;
  bool detector = false;
  bool temp_raw = false;
  std::optional<SensorProfile> profile;
  std::array<std::string, 2> units{"counts", "counts"};
  bool saturation = false;
  std::array<double, 6> lo{}, hi{};
  double rate_hz = 0;
  double gravity = kStandardGravity;
  std::string gravity_source;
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
  // last row, which no parse thread overlaps: a run of the full 2^16 points
  // took about 4 ms for both sensors, a twentieth of ingesting 100 MB.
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
    // A rest is isothermal: it restarts when the temperature has moved.
    if (rest_.active && has_temp_ && std::abs(temp - rest_temp0_) > o_.plateau.edge_tolerance_c) {
      CloseRest(false);
    }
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
      detector_.emplace(r.rate_hz, o.detector);
    } else if (o.noise_from_rests) {
      rests_feed_.Enable(o, r.has_temp, window, AllanCap(o));
    }
  }

  // ---- passes and files
  void BeginPass(int pass) {
    pass_ = pass;
    have_prev_ = false;
    have_ref_ = false;
    cand_n_ = 0;
    cur_ = RunAcc{};
    interval_ = 0;
    motion_active_ = false;
    if (pass == 2 && detector_) {
      intervals_ = detector_->Finish(&noise_floor_, &threshold_);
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
    if (pass_ == 1 && !detector_ && rests_feed_.enabled() && r_.has_pose && r_.has_temp) {
      for (const LogRow& row : batch.rows) Row<true>(row, origin);
    } else {
      for (const LogRow& row : batch.rows) Row<false>(row, origin);
    }
  }

  // One row. kCommon: the common layout of Rows, whatever the settings say.
  template <bool kCommon = false>
  [[gnu::always_inline]] void Row(const LogRow& row, const Origin& origin) {
    const bool counting = kCommon || pass_ == CountingPass();
    const bool has_pose = kCommon || r_.has_pose, has_temp = kCommon || r_.has_temp;
    const bool detector = !kCommon && detector_.has_value();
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
      detector_->Add(row.t, row.v.data());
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
    // (Nothing changes for a row outside runs after one outside runs.)
    if (cur_.active ? key != cur_.key : key >= 0) {
      const bool leaving = cur_.active && cur_.key >= 0;
      CloseRun();
      if (detector && leaving && key < 0) StartMotion();
      if (key >= 0) OpenRun(key, pose, row.t);
    }
    if (key < 0) {
      ++rejected_[kMoving];
      if (detector && motion_active_) AddMotion(row, saturated);
      return;
    }
    if (detector && motion_active_) FinishMotion(row, saturated);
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
  }

  // ---- results
  const TemperatureTrace& trace() const { return trace_; }
  std::vector<RunRecord>& runs() { return runs_; }
  std::vector<RunRecord>& rests() { return rests_feed_.rests(); }
  std::vector<MotionRecord>& motion() { return motion_; }
  std::array<long long, kNumReasons>& rejected() { return rejected_; }
  long long rows_read() const { return rows_read_; }
  long long gaps() const { return gaps_; }
  double longest_gap() const { return longest_gap_; }
  double first_t() const { return first_t_; }
  double last_t() const { return last_t_; }
  double mean_rate() const {
    return period_n_ > 0 && period_sum_ > 0 ? static_cast<double>(period_n_) / period_sum_ : 0;
  }
  size_t intervals_found() const { return intervals_.size(); }
  double noise_floor() const { return noise_floor_; }
  double threshold() const { return threshold_; }
  long long motion_dropped() const { return motion_dropped_; }
  bool motion_capped() const { return motion_capped_; }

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

  void OpenRun(int key, int pose, double t) {
    cur_ = RunAcc{};
    cur_.active = true;
    cur_.key = key;
    cur_.pose = detector_ ? -1 : pose;
    cur_.t_first_row = t;
    cur_.is_static = detector_ || !plan_ || plan_kind_[pose] == 2;
    buf_.Clear();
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
  AllanBuffer buf_;
  VisitTracker run_visits_;
  std::vector<RunRecord> runs_;
  bool last_closed_stored_ = false;
  RestFeed rests_feed_;
  // Detector.
  std::optional<StaticDetector> detector_;
  std::vector<StaticInterval> intervals_;
  size_t interval_ = 0;
  double noise_floor_ = 0, threshold_ = 0;
  // Motion.
  bool motion_active_ = false, motion_bad_ = false, motion_capped_ = false;
  size_t motion_from_ = 0;
  MotionSegment seg_;
  std::optional<MotionRecord> pending_motion_;
  std::vector<MotionRecord> motion_;
  long long motion_dropped_ = 0, motion_samples_ = 0;
};

// ------------------------------------------------------------ helpers
LogReaderOptions ReaderOptions(const IngestOptions& o, const ColumnMapping& mapping) {
  LogReaderOptions r;
  r.mapping = mapping;
  r.threads = o.threads;
  r.block_bytes = o.block_bytes;
  r.max_line_bytes = o.max_line_bytes;
  return r;
}

double MedianRate(const std::string& path, LogReaderOptions ro) {
  ro.threads = 1;
  LogReader reader(path, ro);
  std::vector<double> t;
  while (t.size() < 2001) {
    const RowBatch* b = reader.Next();
    if (b == nullptr) break;
    for (const LogRow& r : b->rows) {
      t.push_back(r.t);
      if (t.size() >= 2001) break;
    }
  }
  std::vector<double> dt;
  for (size_t i = 1; i < t.size(); ++i) {
    if (t[i] > t[i - 1]) dt.push_back(t[i] - t[i - 1]);
  }
  if (dt.empty()) return 0;
  std::nth_element(dt.begin(), dt.begin() + static_cast<std::ptrdiff_t>(dt.size() / 2), dt.end());
  return 1.0 / dt[dt.size() / 2];
}

const std::string* Meta(const std::map<std::string, std::string>& m, const char* key) {
  auto it = m.find(key);
  return it == m.end() || it->second.empty() ? nullptr : &it->second;
}

double MetaNumber(const LogHeader& h, const char* key) {
  const std::string* v = Meta(h.metadata, key);
  if (v == nullptr) return 0;
  double x = 0;
  if (!ParseDouble(*v, &x) || !(x > 0)) {
    ThrowInput({h.path, 0, 0},
               std::string("metadata '") + key + "' is '" + *v + "', expected a positive number",
               std::string("fix the '# ") + key + ": ...' line");
  }
  return x;
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string NormUnit(std::string u) {
  for (char& c : u) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (u == "m/s2" || u == "m/s/s" || u == "mps2") return "m/s^2";
  if (u == "dps" || u == "deg/s" || u == "°/s") return "deg/s";
  if (u == "rad/sec") return "rad/s";
  if (u == "count" || u == "raw" || u == "lsb") return "counts";
  return u;
}

Eigen::Vector3d UpFromAccel(const Eigen::Vector3d& mean, const Resolved& r, bool* ok) {
  Eigen::Vector3d a = mean;
  *ok = true;
  if (r.units[0] == "counts") {
    if (!r.profile) {
      *ok = false;
      return a;
    }
    const SensorChannelProfile& c = r.profile->sensor[0];
    a = (mean - c.zero_counts).cwiseQuotient(c.sensitivity);
  }
  if (a.norm() == 0) {
    *ok = false;
    return a;
  }
  return a.normalized();
}

}  // namespace

double SiToUnit(const std::string& unit_in, bool accel, double gravity_mps2) {
  const std::string unit = NormUnit(unit_in);
  if (accel) {
    if (unit == "m/s^2") return 1;
    if (unit == "g") return 1 / gravity_mps2;
    if (unit == "mg") return 1000 / gravity_mps2;
    return 0;
  }
  if (unit == "rad/s") return 1;
  if (unit == "deg/s") return 180 / kPi;
  if (unit == "mrad/s") return 1000;
  return 0;
}

std::string IngestStageSummary::BriefReport() const {
  std::string s =
      "ingest: " + std::to_string(files.size()) + (files.size() == 1 ? " file, " : " files, ") +
      Human(static_cast<double>(rows_read)) + " rows (" + Human(static_cast<double>(rows_used)) +
      " used), " + std::to_string(plateaus) + (plateaus == 1 ? " plateau, " : " plateaus, ") +
      std::to_string(pose_runs) + " poses";
  if (segmentation == "static detector") {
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
  s << "  segmentation    " << segmentation << "\n";
  if (segmentation == "static detector") {
    s << "  static intervals " << static_intervals << " (noise floor " << detector_noise_floor
      << ", threshold " << detector_threshold << ")\n";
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
  for (const auto& n : notes) s << "  note            " << n << "\n";
  return s.str();
}

PlateausArtifact Ingest(const IngestOptions& o, const std::vector<std::string>& logs,
                        const std::string& plan_path, IngestStageSummary* summary_out) {
  const auto t_begin = std::chrono::steady_clock::now();
  IngestStageSummary summary;
  std::vector<std::string> notes;

  // ---- options
  const bool imu_tk = o.layout == "imu_tk";
  if (!imu_tk && o.layout != "chambercal") {
    throw Error(ErrorKind::kUsage, "unknown layout '" + o.layout + "'",
                "use --layout chambercal or --layout imu_tk");
  }
  if (logs.empty()) throw Error(ErrorKind::kUsage, "no log given", "pass one or more log files");
  if (imu_tk && logs.size() != 2) {
    throw Error(ErrorKind::kUsage,
                "layout imu_tk needs exactly two files (accelerometer, gyroscope), got " +
                    std::to_string(logs.size()),
                "pass --accel FILE --gyro FILE");
  }
  if (o.detect_static != "auto" && o.detect_static != "on" && o.detect_static != "off") {
    throw Error(ErrorKind::kUsage, "detect_static must be auto, on or off");
  }
  if (!(o.max_gap_periods > 1) || !(o.plateau.max_rate_c_per_min > 0) ||
      !(o.plateau.slope_window_s > 0) || !(o.detector.window_s > 0) || !(o.trace_bin_s > 0)) {
    throw Error(ErrorKind::kUsage, "a threshold option is not positive",
                "check --max-gap-periods (> 1), --plateau-max-rate, --plateau-window, "
                "--static-window and the trace bin");
  }

  std::optional<PosePlan> plan;
  if (!plan_path.empty()) plan = ReadPosePlan(plan_path);

  // ---- first file: metadata and layout
  std::vector<ColumnMapping> mappings;
  if (imu_tk) {
    mappings = {ColumnMapping::ImuTk(Field::kAx), ColumnMapping::ImuTk(Field::kGx)};
  } else {
    mappings.assign(logs.size(), o.columns);
  }
  LogHeader first;
  {
    LogReaderOptions ro = ReaderOptions(o, mappings[0]);
    ro.threads = 1;
    LogReader probe(logs[0], ro);
    first = probe.header();
  }
  Resolved r;
  r.has_pose = !imu_tk && first.Has(Field::kPose);
  r.has_temp = !imu_tk && first.Has(Field::kTempC);
  r.has_chamber = !imu_tk && first.Has(Field::kChamberC);
  const auto& meta = first.metadata;
  if (o.detect_static == "on") {
    r.detector = true;
    if (r.has_pose) notes.push_back("pose column ignored: static intervals detected instead");
    r.has_pose = false;
  } else if (o.detect_static == "off") {
    if (!r.has_pose) {
      throw Error(ErrorKind::kUsage, "the log has no pose column and static detection is off",
                  "turn static detection on (auto) for a log without pose ids");
    }
  } else {
    r.detector = !r.has_pose;
  }

  // Profile.
  std::string profile_name = o.profile;
  if (profile_name.empty()) {
    if (const std::string* v = Meta(meta, "sensor")) profile_name = *v;
  }
  if (!profile_name.empty()) {
    const std::string dir = o.profiles_dir.empty() ? DefaultProfilesDir() : o.profiles_dir;
    try {
      r.profile = LoadProfile(profile_name, dir);
    } catch (const Error& e) {
      // A profile named by the log's '# sensor:' line: the error is in the log.
      if (!o.profile.empty() || e.kind() != ErrorKind::kInput || !e.where().file.empty()) throw;
      ThrowInput({first.path, 0, 0}, "metadata 'sensor': " + e.message(), e.hint());
    }
  }
  // Units.
  const std::string* mu_a = Meta(meta, "accel_unit");
  const std::string* mu_g = Meta(meta, "gyro_unit");
  r.units[0] = NormUnit(!o.accel_unit.empty() ? o.accel_unit : mu_a ? *mu_a : "counts");
  r.units[1] = NormUnit(!o.gyro_unit.empty() ? o.gyro_unit : mu_g ? *mu_g : "counts");
  std::string temp_unit = o.temp_unit;
  if (temp_unit.empty()) {
    if (const std::string* v = Meta(meta, "temp_unit")) temp_unit = *v;
  }
  temp_unit = NormUnit(temp_unit);
  if (temp_unit == "counts") {
    if (!r.profile || !r.profile->temperature.available) {
      ThrowInput({first.path, 0, 0},
                 "temperature is in raw counts but " +
                     (r.profile ? "profile '" + r.profile->name + "' has no temperature conversion"
                                : std::string("no sensor profile is given")),
                 "name the sensor profile (--profile or '# sensor:') or log temp_c in deg C");
    }
    r.temp_raw = true;
  } else if (!temp_unit.empty() && temp_unit != "c" && temp_unit != "degc" &&
             temp_unit != "celsius" && temp_unit != "deg c") {
    ThrowInput({first.path, 0, 0}, "unknown temperature unit '" + temp_unit + "'",
               "use temp_unit c (degrees Celsius) or counts (raw register)");
  }
  // Gravity.
  if (o.gravity_mps2 > 0) {
    r.gravity = o.gravity_mps2;
    r.gravity_source = "option";
  } else if (o.has_latitude) {
    r.gravity = NormalGravity(o.latitude_deg, o.height_m);
    r.gravity_source = "WGS84 normal gravity at latitude " + FormatDouble(o.latitude_deg) +
                       " deg, height " + FormatDouble(o.height_m) + " m";
  } else if (const double g = MetaNumber(first, "gravity_mps2"); g > 0) {
    r.gravity = g;
    r.gravity_source = "log metadata";
  } else {
    r.gravity = kStandardGravity;
    r.gravity_source = "standard gravity";
    notes.push_back(
        "no site given: standard gravity 9.80665 m/s^2 used (give --gravity or "
        "--latitude-deg/--height-m)");
  }
  if (!IsEarthGravity(r.gravity)) {
    const std::string message = "gravity " + FormatDouble(r.gravity) + " m/s^2 is not on Earth";
    if (r.gravity_source == "log metadata") {
      // Bad data in the log, not a bad option.
      ThrowInput({first.path, 0, 0}, "metadata 'gravity_mps2': " + message,
                 "fix the '# gravity_mps2: ...' line, or give --gravity");
    }
    throw Error(ErrorKind::kUsage, message, "give local gravity in m/s^2 (about 9.78 .. 9.83)");
  }
  // Saturation limits.
  if (o.check_saturation && r.profile) {
    r.saturation = true;
    for (int s = 0; s < 2; ++s) {
      const SensorChannelProfile& c = r.profile->sensor[s];
      double lo = c.counts_min, hi = c.counts_max;
      if (r.units[s] != "counts") {
        const double f = SiToUnit(r.units[s], s == 0, r.gravity);
        if (f > 0) {
          lo = -c.full_scale_si * f;
          hi = c.full_scale_si * f;
        } else {
          lo = -std::numeric_limits<double>::infinity();
          hi = std::numeric_limits<double>::infinity();
          notes.push_back(std::string("unit '") + r.units[s] + "' of the " +
                          (s == 0 ? "accelerometer" : "gyroscope") +
                          " is not known: saturation not checked");
        }
      }
      for (int i = 0; i < 3; ++i) {
        r.lo[3 * s + i] = lo;
        r.hi[3 * s + i] = hi;
      }
    }
  } else if (o.check_saturation) {
    notes.push_back("no sensor profile: saturation not checked");
  }
  // Rate.
  if (o.rate_hz > 0) {
    r.rate_hz = o.rate_hz;
  } else if (!imu_tk && mappings[0].rate_hz > 0 && !first.Has(Field::kT)) {
    r.rate_hz = mappings[0].rate_hz;
  } else if (const double m = MetaNumber(first, "rate_hz"); m > 0) {
    r.rate_hz = m;
  } else {
    r.rate_hz = MedianRate(logs[0], ReaderOptions(o, mappings[0]));
    if (!(r.rate_hz > 0)) {
      ThrowInput({logs[0], 0, 0}, "cannot tell the sample rate: fewer than two distinct times",
                 "give the rate (--rate-hz) or more data");
    }
  }
  if (plan && r.has_pose == false && !r.detector) {
    notes.push_back("pose plan given but not used");
  }

  // ---- passes
  Processor proc(o, plan, r);
  const int passes = proc.TwoPasses() ? 2 : 1;
  long long total_bytes = 0;
  std::map<std::string, std::string> metadata = first.metadata;
  std::vector<long long> sizes(logs.size(), 0);
  auto last_progress = std::chrono::steady_clock::now();
  long long bytes_before = 0;
  auto report = [&](int pass, size_t file_index, const LogReader& reader, long long rows,
                    bool force) {
    if (!o.progress) return;
    const auto now = std::chrono::steady_clock::now();
    if (!force &&
        std::chrono::duration<double>(now - last_progress).count() < o.progress_interval_s) {
      return;
    }
    last_progress = now;
    IngestProgress p;
    p.pass = pass;
    p.passes = passes;
    p.file_index = static_cast<int>(file_index);
    p.file_count = static_cast<int>(logs.size());
    p.file = logs[file_index];
    p.bytes_done = bytes_before + reader.BytesConsumed();
    p.bytes_total = total_bytes;
    p.rows = rows;
    p.elapsed_s = std::chrono::duration<double>(now - t_begin).count();
    const double done_all = static_cast<double>(p.bytes_done) +
                            static_cast<double>(pass - 1) * static_cast<double>(total_bytes);
    p.mb_per_s = p.elapsed_s > 0 ? done_all / 1e6 / p.elapsed_s : 0;
    const double left = static_cast<double>(passes) * static_cast<double>(total_bytes) - done_all;
    p.eta_s = p.mb_per_s > 0 ? left / 1e6 / p.mb_per_s : 0;
    o.progress(p);
  };

  for (int pass = 1; pass <= passes; ++pass) {
    proc.BeginPass(pass);
    bytes_before = 0;
    long long rows = 0;
    if (!imu_tk) {
      for (size_t f = 0; f < logs.size(); ++f) {
        LogReader reader(logs[f], ReaderOptions(o, mappings[f]));
        const LogHeader& h = reader.header();
        if (pass == 1) {
          sizes[f] = h.file_bytes;
          total_bytes = 0;
          for (long long s : sizes) total_bytes += s;
          if (f > 0) {
            for (const char* key : {"unit", "sensor", "accel_unit", "gyro_unit", "temp_unit",
                                    "rate_hz", "gravity_mps2"}) {
              const std::string* a = Meta(first.metadata, key);
              const std::string* b = Meta(h.metadata, key);
              if (a && b && *a != *b) {
                ThrowInput({h.path, 0, 0},
                           std::string("metadata '") + key + "' is '" + *b + "' here but '" + *a +
                               "' in " + first.path,
                           "the files of one sweep must come from one unit and configuration");
              }
            }
            for (const auto& [k, v] : h.metadata) {
              auto it = metadata.find(k);
              if (it == metadata.end()) {
                metadata.emplace(k, v);
              }
            }
            const bool pose = h.Has(Field::kPose), temp = h.Has(Field::kTempC);
            if ((pose != first.Has(Field::kPose) && o.detect_static != "on") ||
                temp != first.Has(Field::kTempC) ||
                h.Has(Field::kChamberC) != first.Has(Field::kChamberC)) {
              ThrowInput({h.path, h.header_line, 1},
                         "columns differ from the first file " + first.path +
                             " (pose, temp_c and chamber_c must be present in all files or none)",
                         "pass files of one recording setup");
            }
          }
        }
        proc.BeginFile();
        while (const RowBatch* b = reader.Next()) {
          const Origin origin{&reader, b};
          proc.Rows(*b, origin);
          rows += static_cast<long long>(b->rows.size());
          report(pass, f, reader, rows, false);
        }
        bytes_before += h.file_bytes;
      }
    } else {
      // Merge the two files on their timestamps.
      LogReader acc(logs[0], ReaderOptions(o, mappings[0]));
      LogReader gyr(logs[1], ReaderOptions(o, mappings[1]));
      sizes[0] = acc.header().file_bytes;
      sizes[1] = gyr.header().file_bytes;
      total_bytes = sizes[0] + sizes[1];
      proc.BeginFile();
      auto first_batch = [](LogReader& rd) {
        const RowBatch* b = rd.Next();
        while (b && b->rows.empty()) b = rd.Next();
        return b;
      };
      const RowBatch* ba = first_batch(acc);
      const RowBatch* bg = first_batch(gyr);
      size_t ia = 0, ig = 0;
      double ta_prev = -std::numeric_limits<double>::infinity(), tg_prev = ta_prev;
      long long unmatched = 0;
      auto advance = [](LogReader& rd, const RowBatch*& b, size_t& i) {
        if (++i >= b->rows.size()) {
          b = rd.Next();
          i = 0;
          while (b && b->rows.empty()) b = rd.Next();
        }
      };
      auto check_time = [](const LogReader& rd, const RowBatch& b, const LogRow& row,
                           double* prev) {
        if (!(row.t > *prev)) {
          rd.ThrowAt(b, row, Field::kT,
                     "time does not increase: t = " + FormatDouble(row.t) +
                         " s after t = " + FormatDouble(*prev) + " s",
                     "t must be monotonic (seconds)");
        }
        *prev = row.t;
      };
      bool checked_a = false, checked_g = false;
      while (ba && bg) {
        const LogRow& ra = ba->rows[ia];
        const LogRow& rg = bg->rows[ig];
        if (!checked_a) check_time(acc, *ba, ra, &ta_prev), checked_a = true;
        if (!checked_g) check_time(gyr, *bg, rg, &tg_prev), checked_g = true;
        if (std::abs(ra.t - rg.t) <= o.merge_tolerance_s) {
          LogRow m = ra;
          m.v[3] = rg.v[3];
          m.v[4] = rg.v[4];
          m.v[5] = rg.v[5];
          proc.Row(m, Origin{&acc, ba});
          ++rows;
          advance(acc, ba, ia);
          advance(gyr, bg, ig);
          checked_a = checked_g = false;
        } else if (ra.t < rg.t) {
          ++unmatched;
          advance(acc, ba, ia);
          checked_a = false;
        } else {
          ++unmatched;
          advance(gyr, bg, ig);
          checked_g = false;
        }
        if ((rows & 0xffff) == 0) report(pass, 0, acc, rows, false);
      }
      while (ba) {
        if (!checked_a) check_time(acc, *ba, ba->rows[ia], &ta_prev);
        checked_a = false;
        ++unmatched;
        advance(acc, ba, ia);
      }
      while (bg) {
        if (!checked_g) check_time(gyr, *bg, bg->rows[ig], &tg_prev);
        checked_g = false;
        ++unmatched;
        advance(gyr, bg, ig);
      }
      if (pass == passes) {
        proc.rejected()[kUnmatched] += unmatched;
        summary.rows_read += unmatched;
      }
      bytes_before = total_bytes;
    }
    proc.EndPass();
  }

  // ---- plateaus
  std::vector<RunRecord>& runs = proc.runs();
  auto& rejected = proc.rejected();
  if (runs.empty()) {
    // Say where the rows went: "every row has pose -1" is wrong when they were
    // rejected (saturated, temperature glitches, short runs after time gaps).
    std::string why;
    for (int k = 0; k < kNumReasons; ++k) {
      if (rejected[k] > 0) {
        why += (why.empty() ? "; rows rejected: " : ", ") + std::string(ReasonName(k)) + " " +
               std::to_string(rejected[k]);
      }
    }
    ThrowInput({logs[0], 0, 0},
               r.detector ? "no static interval found in the log" + why
                          : "no settled pose run in the log (every row has pose -1, or the runs "
                            "are too short)" +
                                why,
               r.detector ? "check the log (it must hold still between moves), or set the "
                            "detector threshold (--static-threshold-factor, --static-min-s)"
                          : "check the pose column: the id of the plan pose while settled, -1 "
                            "while moving");
  }
  PlateausArtifact a;
  std::vector<PlateauSpan> spans;
  std::vector<int> run_plateau(runs.size(), -1);
  const TemperatureTrace& trace = proc.trace();
  if (!r.has_temp) {
    PlateauSpan s;
    s.t_start_s = proc.first_t();
    s.t_end_s = proc.last_t();
    spans.push_back(s);
    std::fill(run_plateau.begin(), run_plateau.end(), 0);
    notes.push_back("the log has no temperature: one plateau, temperature unknown");
    summary.segmentation = r.detector ? "static detector" : "pose column";
  } else if (o.plateau.ramp_bin_c > 0) {
    std::vector<RunSpan> rs;
    for (const RunRecord& rec : runs)
      rs.push_back({rec.stats.t_start_s, rec.stats.t_end_s, rec.stats.temp_c});
    run_plateau = GroupRampRuns(rs, trace, o.plateau, &spans);
    summary.segmentation = "ramp bins";
  } else {
    spans = FindPlateaus(trace, o.plateau);
    double tmin = std::numeric_limits<double>::infinity(), tmax = -tmin;
    for (const auto& b : trace.bins()) {
      tmin = std::min(tmin, b.temp_min);
      tmax = std::max(tmax, b.temp_max);
    }
    if (tmax - tmin < o.plateau.merge_tolerance_c) {
      // Isothermal log (e.g. shorter than a plateau): the whole log is one.
      spans.clear();
      PlateauSpan s;
      s.t_start_s = proc.first_t();
      s.t_end_s = proc.last_t();
      spans.push_back(s);
    }
    if (spans.empty()) {
      ThrowInput({logs[0], 0, 0},
                 "no temperature plateau found: |dT/dt| never stays below " +
                     FormatDouble(o.plateau.max_rate_c_per_min) + " deg C/min for " +
                     FormatDouble(o.plateau.min_duration_s) + " s (temperature " + Fixed(tmin, 2) +
                     " .. " + Fixed(tmax, 2) + " deg C)",
                 "raise --plateau-max-rate, lower --plateau-min-s, or use --ramp-bin-c for a "
                 "continuous ramp");
    }
    for (size_t i = 0; i < runs.size(); ++i) {
      run_plateau[i] = FindSpan(spans, 0.5 * (runs[i].stats.t_start_s + runs[i].stats.t_end_s));
    }
    summary.segmentation = r.detector ? "static detector" : "pose column";
  }
  // Pose matching of detected intervals.
  if (r.detector && plan) {
    int unmatched = 0;
    bool ok_all = true;
    const double cos_max = std::cos(o.max_match_angle_deg * kPi / 180);
    for (RunRecord& rec : runs) {
      bool ok = false;
      const Eigen::Vector3d up = UpFromAccel(rec.stats.mean[0], r, &ok);
      if (!ok) {
        ok_all = false;
        break;
      }
      double best = -2;
      int best_id = -1;
      for (const Pose& p : plan->poses) {
        if (!p.IsStatic()) continue;
        const double c = p.up.dot(up);
        if (c > best) {
          best = c;
          best_id = p.id;
        }
      }
      if (best >= cos_max) {
        rec.stats.pose = best_id;
      } else {
        ++unmatched;
      }
    }
    if (!ok_all) {
      notes.push_back(
          "static intervals not matched to the plan: raw counts need a sensor "
          "profile for the accelerometer zero offset");
    } else if (unmatched > 0) {
      notes.push_back(std::to_string(unmatched) + " static intervals matched no plan pose within " +
                      FormatDouble(o.max_match_angle_deg) + " deg (pose -1)");
    }
  }
  // Assemble.
  std::vector<int> plateau_of_span(spans.size(), -1);
  std::vector<std::vector<size_t>> members(spans.size());
  long long used = 0;
  for (size_t i = 0; i < runs.size(); ++i) {
    if (run_plateau[i] < 0) {
      rejected[kOutsidePlateau] += runs[i].stats.n_samples;
    } else {
      members[static_cast<size_t>(run_plateau[i])].push_back(i);
      used += runs[i].stats.n_samples;
    }
  }
  std::vector<long long> run_index_in_plateau(runs.size(), -1);
  int empty_spans = 0;
  for (size_t s = 0; s < spans.size(); ++s) {
    if (members[s].empty()) {
      ++empty_spans;
      continue;
    }
    Plateau p;
    p.index = static_cast<int>(a.plateaus.size());
    p.temp_known = r.has_temp;
    double wsum = 0, tsum = 0;
    p.temp_min_c = std::numeric_limits<double>::infinity();
    p.temp_max_c = -p.temp_min_c;
    const RunRecord* noise_run = nullptr;
    for (size_t i : members[s]) {
      const RunRecord& rec = runs[i];
      run_index_in_plateau[i] = static_cast<long long>(p.poses.size());
      p.poses.push_back(rec.stats);
      const double w = static_cast<double>(rec.stats.n_samples);
      wsum += w;
      tsum += w * rec.stats.temp_c;
      p.temp_min_c = std::min(p.temp_min_c, rec.temp_min);
      p.temp_max_c = std::max(p.temp_max_c, rec.temp_max);
      if (rec.noise && (noise_run == nullptr || rec.stats.n_samples > noise_run->stats.n_samples)) {
        noise_run = &rec;
      }
    }
    p.temp_c = r.has_temp ? tsum / wsum : 0;
    if (!r.has_temp) p.temp_min_c = p.temp_max_c = 0;
    p.t_start_s = std::min(spans[s].t_start_s, p.poses.front().t_start_s);
    p.t_end_s = std::max(spans[s].t_end_s, p.poses.back().t_end_s);
    // Rests labelled -1 inside the plateau qualify when they look like its
    // static pose runs (not a slow motion, not a spinning rate table).
    std::vector<double> acc_var, gyr_var;
    std::array<std::vector<double>, 3> gyr_mean;
    for (size_t i : members[s]) {
      if (!runs[i].is_static || runs[i].stats.n_samples < 2) continue;
      acc_var.push_back(runs[i].stats.cov[0].trace() / 3);
      gyr_var.push_back(runs[i].stats.cov[1].trace() / 3);
      for (int k = 0; k < 3; ++k) gyr_mean[k].push_back(runs[i].stats.mean[1][k]);
    }
    if (!acc_var.empty()) {
      const double ma = Median(acc_var), mg = Median(gyr_var);
      std::array<double, 3> mm;
      for (int k = 0; k < 3; ++k) mm[k] = Median(gyr_mean[k]);
      for (const RunRecord& rest : proc.rests()) {
        const double mid = 0.5 * (rest.stats.t_start_s + rest.stats.t_end_s);
        if (mid < p.t_start_s || mid > p.t_end_s) continue;
        bool ok = rest.stats.cov[0].trace() / 3 <= o.rest_variance_factor * ma &&
                  rest.stats.cov[1].trace() / 3 <= o.rest_variance_factor * mg;
        for (int k = 0; k < 3 && ok; ++k) {
          ok = std::abs(rest.stats.mean[1][k] - mm[k]) <= o.rest_gyro_sigmas * std::sqrt(mg);
        }
        if (ok && (noise_run == nullptr || rest.stats.n_samples > noise_run->stats.n_samples)) {
          noise_run = &rest;
        }
      }
    }
    if (noise_run) {
      p.noise = noise_run->noise;
      ++summary.noise_plateaus;
      summary.noise_rows += noise_run->stats.n_samples;
      if (r.has_pose && noise_run->stats.pose < 0) {
        summary.noise_rows_labelled_moving += noise_run->stats.n_samples;
      }
    }
    plateau_of_span[s] = p.index;
    a.plateaus.push_back(std::move(p));
  }
  if (empty_spans > 0) {
    notes.push_back(std::to_string(empty_spans) +
                    " stable temperature periods without settled poses left out");
  }
  {
    std::vector<double> temps;
    for (const Plateau& p : a.plateaus) temps.push_back(p.temp_c);
    const std::vector<std::string> dirs = PlateauDirections(temps);
    for (size_t i = 0; i < a.plateaus.size(); ++i) a.plateaus[i].direction = dirs[i];
  }
  int motion_kept = 0;
  for (MotionRecord& m : proc.motion()) {
    if (m.to_run >= runs.size()) continue;
    const int pa = run_plateau[m.from_run], pb = run_plateau[m.to_run];
    if (pa < 0 || pa != pb) continue;
    Plateau& p = a.plateaus[static_cast<size_t>(plateau_of_span[static_cast<size_t>(pa)])];
    m.segment.from = static_cast<int>(run_index_in_plateau[m.from_run]);
    m.segment.to = static_cast<int>(run_index_in_plateau[m.to_run]);
    // Only consecutive stored runs bracket a motion.
    if (m.segment.to != m.segment.from + 1) continue;
    p.motion.push_back(std::move(m.segment));
    ++motion_kept;
  }
  if (proc.motion_dropped() > 0) {
    notes.push_back(std::to_string(proc.motion_dropped()) +
                    " motion segments left out: the gyroscope saturated during the motion");
  }
  if (proc.motion_capped()) {
    notes.push_back("motion samples capped at " + std::to_string(o.max_motion_samples) +
                    ": later motion segments left out");
  }
  if (proc.gaps() > 0) {
    notes.push_back(std::to_string(proc.gaps()) + " time gaps longer than " +
                    FormatDouble(o.max_gap_periods) + " sample periods (longest " +
                    Fixed(proc.longest_gap(), 3) + " s); runs were split at the gaps");
  }

  // ---- artifact
  a.unit_id = !o.unit_id.empty()       ? o.unit_id
              : Meta(metadata, "unit") ? *Meta(metadata, "unit")
                                       : Stem(logs[0]);
  a.sensor_profile = r.profile ? r.profile->name : "";
  a.metadata = metadata;
  a.units = r.units;
  a.gravity_mps2 = r.gravity;
  if (plan) a.plan = *plan;
  trace.Decimate(o.trace_points, &a.trace_t_s, &a.trace_temp_c, &a.trace_chamber_c);
  a.summary.files = logs;
  a.summary.rows_read = proc.rows_read() + summary.rows_read;
  a.summary.rows_used = used;
  for (int k = 0; k < kNumReasons; ++k) {
    if (rejected[k] > 0) a.summary.rejected[ReasonName(k)] = rejected[k];
  }
  a.summary.duration_s = proc.last_t() - proc.first_t();
  a.summary.rate_hz = proc.mean_rate() > 0 ? proc.mean_rate() : r.rate_hz;
  a.summary.notes = notes;

  // Accounting must close: every row is used or rejected for a reason.
  long long rej_total = 0;
  for (const auto& [k, v] : a.summary.rejected) rej_total += v;
  if (a.summary.rows_used + rej_total != a.summary.rows_read) {
    throw Error(ErrorKind::kInternal,
                "row accounting does not close: " + std::to_string(a.summary.rows_read) +
                    " read, " + std::to_string(a.summary.rows_used) + " used, " +
                    std::to_string(rej_total) + " rejected");
  }

  summary.files = logs;
  for (long long s : sizes) summary.bytes += s;
  summary.passes = passes;
  summary.rows_read = a.summary.rows_read;
  summary.rows_used = a.summary.rows_used;
  summary.rejected = a.summary.rejected;
  summary.plateaus = static_cast<int>(a.plateaus.size());
  for (const Plateau& p : a.plateaus) summary.pose_runs += static_cast<int>(p.poses.size());
  summary.static_intervals = static_cast<int>(proc.intervals_found());
  summary.motion_segments = motion_kept;
  summary.detector_noise_floor = proc.noise_floor();
  summary.detector_threshold = proc.threshold();
  summary.time_gaps = proc.gaps();
  summary.longest_gap_s = proc.longest_gap();
  summary.gravity_mps2 = r.gravity;
  summary.gravity_source = r.gravity_source;
  summary.profile = a.sensor_profile;
  summary.rate_hz = a.summary.rate_hz;
  summary.notes = notes;
  summary.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_begin).count();
  summary.mb_per_s =
      summary.seconds > 0 ? static_cast<double>(summary.bytes) * passes / 1e6 / summary.seconds : 0;
  if (summary_out) *summary_out = summary;
  return a;
}

}  // namespace chambercal::ingest
