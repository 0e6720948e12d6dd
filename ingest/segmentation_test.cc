#include "ingest/segmentation.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "core/artifacts.h"

namespace chambercal::ingest {
namespace {

// Sensor temperature of a chamber program: setpoints held `hold_s` each,
// linear air ramps at `ramp_c_per_min`, the sensor following the air with a
// first-order lag of `lag_s`, reading noise and 0.01 deg C quantisation.
struct Profile {
  std::vector<double> t, temp;
  std::vector<std::pair<double, double>> holds;  // air at setpoint [start, end]
};

Profile ChamberProfile(const std::vector<double>& setpoints, double hold_s, double ramp_c_per_min,
                       double lag_s, double rate_hz, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0, 0.02);
  Profile p;
  double air = setpoints.front(), sensor = air, t = 0;
  const double dt = 1 / rate_hz;
  auto run = [&](double duration, double target) {
    const double step = (target - air) / (duration * rate_hz);
    for (double e = 0; e < duration; e += dt, t += dt) {
      air += step;
      sensor += (air - sensor) * dt / lag_s;
      p.t.push_back(t);
      p.temp.push_back(std::round((sensor + noise(rng)) * 100) / 100);
    }
    air = target;
  };
  for (size_t i = 0; i < setpoints.size(); ++i) {
    if (i > 0) {
      run(std::abs(setpoints[i] - air) / ramp_c_per_min * 60, setpoints[i]);
    }
    const double start = t;
    run(hold_s, setpoints[i]);
    p.holds.push_back({start, t});
  }
  return p;
}

// A 64-bit linear congruential generator (Knuth's MMIX constants), top 53
// bits: the histogram tests' values, the same with every standard library.
struct Lcg {
  uint64_t state;
  uint64_t operator()() {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return state >> 11;
  }
};

TemperatureTrace TraceOf(const Profile& p, double bin_s = 1.0) {
  TemperatureTrace trace(bin_s);
  for (size_t i = 0; i < p.t.size(); ++i) trace.Add(p.t[i], p.temp[i]);
  return trace;
}

TEST(TemperatureTrace, CoarsensToStayBounded) {
  TemperatureTrace trace(0.5, 64);
  long long n = 0;
  double sum = 0;
  for (int i = 0; i < 20000; ++i) {
    const double t = i * 0.1, v = std::sin(i * 1e-3);
    trace.Add(t, v);
    ++n;
    sum += v;
  }
  EXPECT_LE(trace.bins().size(), 64u);
  EXPECT_GE(trace.bin_s(), 2000.0 / 64);
  long long total = 0;
  double s = 0;
  for (const auto& b : trace.bins()) {
    total += b.n;
    s += b.temp_sum;
  }
  EXPECT_EQ(total, n);
  EXPECT_NEAR(s, sum, 1e-9 * n);
  std::vector<double> t, temp, chamber;
  trace.Decimate(10, &t, &temp, &chamber);
  EXPECT_LE(t.size(), 10u);
  EXPECT_TRUE(chamber.empty());  // no chamber samples
  for (size_t i = 1; i < t.size(); ++i) EXPECT_GT(t[i], t[i - 1]);
}

TEST(Plateaus, SlopeOfALineIsExact) {
  TemperatureTrace trace(1.0);
  for (int i = 0; i < 10000; ++i) trace.Add(i * 0.05, 3 + 0.01 * i * 0.05);
  const auto slope = TraceSlopes(trace, 60);
  for (size_t i = 0; i < slope.size(); ++i) {
    if (!std::isnan(slope[i])) {
      EXPECT_NEAR(slope[i], 0.01, 1e-9) << i;
    }
  }
  // The edges have half windows but still enough data; none is NaN.
  EXPECT_FALSE(std::isnan(slope.front()));
}

// A sweep with heating and cooling: every hold is found, at its temperature,
// with the directions of the program.
TEST(Plateaus, FindsHoldsOfAChamberProgram) {
  const std::vector<double> sp = {-40, 25, 85, 25};
  const double lag = 60, hold = 900;
  const Profile p = ChamberProfile(sp, hold, 3, lag, 10, 1);
  const auto spans = FindPlateaus(TraceOf(p), PlateauOptions{});
  ASSERT_EQ(spans.size(), sp.size());
  std::vector<double> temps;
  for (size_t i = 0; i < sp.size(); ++i) {
    // Mean over the span: the lag tail (|dT/dt| < 0.1 deg C/min means the
    // sensor is within 6 s x 0.1/60... = 0.1 deg C of the air, tau x rate)
    // pulls it at most ~0.1 deg C from the setpoint.
    EXPECT_NEAR(spans[i].temp_c, sp[i], 0.1) << i;
    // The span lies inside the hold (plus the lag's tail of < 0.25 deg C at
    // the start) and covers its settled part: the sensor is within 0.1 deg C
    // after lag * ln(|step| / 0.1) <= 60 * ln(650) = 389 s.
    EXPECT_GE(spans[i].t_start_s, p.holds[i].first - 1) << i;
    EXPECT_LE(spans[i].t_start_s, p.holds[i].first + 400) << i;
    EXPECT_GE(spans[i].t_end_s, p.holds[i].second - 5) << i;
    EXPECT_LE(spans[i].t_end_s, p.holds[i].second + 60) << i;
    temps.push_back(spans[i].temp_c);
  }
  EXPECT_EQ(PlateauDirections(temps), (std::vector<PlateauDirection>{
                                          PlateauDirection::kFirst, PlateauDirection::kHeating,
                                          PlateauDirection::kHeating, PlateauDirection::kCooling}));
  EXPECT_EQ(FindSpan(spans, 0.5 * (spans[1].t_start_s + spans[1].t_end_s)), 1);
  EXPECT_EQ(FindSpan(spans, spans[1].t_end_s + 1), -1);
}

TEST(Plateaus, ShortDisturbanceDoesNotSplitAPlateau) {
  TemperatureTrace trace(1.0);
  std::mt19937_64 rng(2);
  std::normal_distribution<double> noise(0, 0.02);
  for (int i = 0; i < 12000; ++i) {
    const double t = i * 0.1;
    // A 0.6 deg C bump for 40 s (a door opened) in the middle.
    const double bump = (t > 580 && t < 620) ? 0.6 * std::sin((t - 580) / 40 * 3.14159) : 0;
    trace.Add(t, 30 + bump + noise(rng));
  }
  PlateauOptions o;
  o.edge_tolerance_c = 0.1;
  const auto spans = FindPlateaus(trace, o);
  ASSERT_EQ(spans.size(), 1u);
  EXPECT_LT(spans[0].t_start_s, 61);
  EXPECT_GT(spans[0].t_end_s, 1140);
  o.merge_tolerance_c = 0.3;  // the bump now leaves the tolerance
  EXPECT_EQ(FindPlateaus(trace, o).size(), 2u);
}

TEST(Plateaus, ContinuousRampGroupsRunsIntoBins) {
  // 0 -> 40 -> 0 deg C at 1 deg C/min; a run of 20 s every 60 s.
  TemperatureTrace trace(1.0);
  std::vector<RunSpan> runs;
  for (int s = 0; s < 4800; ++s) {
    const double temp = s < 2400 ? s / 60.0 : (4800 - s) / 60.0;
    trace.Add(s, temp);
    if (s % 60 == 20) runs.push_back({static_cast<double>(s), s + 20.0, temp + 1 / 6.0});
  }
  PlateauOptions o;
  o.ramp_bin_c = 10;
  std::vector<PlateauSpan> spans;
  const auto index = GroupRampRuns(runs, trace, o, &spans);
  // Heating through bins 0..3, then cooling through bins 3..0.
  ASSERT_EQ(spans.size(), 8u);
  std::vector<double> temps;
  for (const auto& s : spans) temps.push_back(s.temp_c);
  const auto dirs = PlateauDirections(temps);
  EXPECT_EQ(dirs[1], PlateauDirection::kHeating);
  EXPECT_EQ(dirs[5], PlateauDirection::kCooling);
  for (size_t k = 0; k < runs.size(); ++k) {
    const int bin = static_cast<int>(std::floor(runs[k].temp_c / 10));
    const bool heating = runs[k].t_start_s < 2400;
    EXPECT_EQ(index[k], heating ? bin : 7 - bin) << k;
  }
  EXPECT_NEAR(spans[0].temp_c, 5, 0.6);
}

TEST(MovingVariance, MatchesDirectComputation) {
  std::mt19937_64 rng(4);
  std::normal_distribution<double> noise(0, 5);
  const size_t w = 37;
  MovingVariance mv(w);
  std::vector<std::array<double, 3>> xs;
  for (int i = 0; i < 20000; ++i) {
    std::array<double, 3> x = {32768 + noise(rng), -1e4 + noise(rng), noise(rng) * (1 + i % 7)};
    xs.push_back(x);
    const double m = mv.Add(x.data());
    if (xs.size() < w) {
      EXPECT_LT(m, 0);
      continue;
    }
    double norm2 = 0;
    for (int a = 0; a < 3; ++a) {
      double mean = 0, ss = 0;
      for (size_t k = xs.size() - w; k < xs.size(); ++k) mean += xs[k][a];
      mean /= w;
      for (size_t k = xs.size() - w; k < xs.size(); ++k)
        ss += (xs[k][a] - mean) * (xs[k][a] - mean);
      norm2 += (ss / (w - 1)) * (ss / (w - 1));
    }
    ASSERT_NEAR(m, std::sqrt(norm2), 1e-8 * std::sqrt(norm2)) << i;
  }
}

// The strided version: a metric exactly at the ends of strides once a
// window of whole strides is full, and then the two-pass variance of that
// window's samples, through resets, large offsets and recomputations.
TEST(StridedMovingVariance6, MatchesDirectComputationAtTheEndOfEachStride) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> noise(0, 3);
  for (const auto& [window, stride] :
       {std::pair<size_t, size_t>{64, 1}, {37, 4}, {500, 7}, {1024, 8}, {3, 8}}) {
    StridedMovingVariance6 mv(window, stride);
    const size_t n = mv.window();
    ASSERT_EQ(n % stride, 0u);
    ASSERT_GE(n, 2 * stride);
    const auto whole = static_cast<size_t>(std::llround(static_cast<double>(window) / stride));
    EXPECT_EQ(n, stride * std::max<size_t>(2, whole));
    std::vector<std::array<double, 6>> since_reset;
    for (int i = 0; i < 20000; ++i) {
      if (i % 4999 == 0) {  // a discontinuity
        mv.Reset();
        since_reset.clear();
      }
      std::array<double, 6> x;
      for (int k = 0; k < 6; ++k) {
        x[k] = (k == 2 ? 32768 : -7.25 * k) + noise(rng) * (1 + (i / 300) % 5);
      }
      if (i % 13 == 0) x[4] = std::round(x[4]);
      since_reset.push_back(x);
      double m2[2] = {-5, -5};
      const bool got = mv.Add(x.data(), m2);
      ASSERT_EQ(mv.count(), since_reset.size());
      const bool want = since_reset.size() >= n && since_reset.size() % stride == 0;
      ASSERT_EQ(got, want) << window << " " << stride << " " << i;
      if (!got) continue;
      for (int t = 0; t < 2; ++t) {
        double norm2 = 0;
        for (int a = 3 * t; a < 3 * t + 3; ++a) {
          double mean = 0, ss = 0;
          for (size_t j = since_reset.size() - n; j < since_reset.size(); ++j) {
            mean += since_reset[j][a];
          }
          mean /= static_cast<double>(n);
          for (size_t j = since_reset.size() - n; j < since_reset.size(); ++j) {
            ss += (since_reset[j][a] - mean) * (since_reset[j][a] - mean);
          }
          const double var = ss / static_cast<double>(n - 1);
          norm2 += var * var;
        }
        ASSERT_NEAR(m2[t], norm2, 1e-9 * norm2) << window << " " << stride << " " << i;
      }
    }
  }
}

TEST(LogHistogram, QuantilesWithinBinResolution) {
  LogHistogram h;
  for (int i = 1; i <= 10000; ++i) h.Add(i * 0.5);
  h.Add(0);
  // A bin is at most 2^-5 = 3.1 % wide; the centre is within half of that.
  EXPECT_NEAR(h.Quantile(0.1) / 500.0, 1.0, 0.016);
  EXPECT_NEAR(h.Quantile(0.5) / 2500.0, 1.0, 0.016);
  EXPECT_EQ(LogHistogram().Quantile(0.5), 0);
}

// Quantile is exact at the bin level whenever it is asked: values that
// repeat a bin (as a moving variance does) and values that leave it, zeros
// among them, the first value in bin 0, and a quantile asked in the middle
// of a run, against a reference that keeps every value.
TEST(LogHistogram, QuantilesMatchAllValuesAtEveryPoint) {
  const auto centre = [](double v) {
    const uint64_t b = std::bit_cast<uint64_t>(v) >> 47;
    return std::bit_cast<double>((b << 47) | (uint64_t{1} << 46));
  };
  LogHistogram h;
  std::vector<double> all;  // positive values, sorted for each check
  long long zeros = 0;
  Lcg next{12345ull};
  const auto add = [&](double v) {
    h.Add(v);
    if (v > 0) {
      all.push_back(v);
    } else {
      ++zeros;
    }
  };
  for (int step = 0; step < 3000; ++step) {
    const uint64_t r = next();
    const int repeat = 1 + static_cast<int>(r % 40);
    double v = r % 17 == 0 ? 0.0 : std::ldexp(1.0 + (r % 1000) / 1000.0, static_cast<int>(r % 9));
    // Once a run in bin 0 (the bin an empty run names) below all others.
    if (step == 1500) v = std::numeric_limits<double>::denorm_min();
    for (int k = 0; k < repeat; ++k) add(v);
    if (step % 7 != 0) continue;
    std::vector<double> sorted = all;
    std::sort(sorted.begin(), sorted.end());
    for (double q : {0.05, 0.3, 0.5, 0.77, 0.99}) {
      const long long target =
          static_cast<long long>(std::floor(q * static_cast<double>(h.count())));
      const double want =
          target < zeros ? 0.0 : centre(sorted[static_cast<size_t>(target - zeros)]);
      ASSERT_EQ(h.Quantile(q), want) << "step " << step << " q " << q;
    }
  }
}

// The values between two quantiles are counted in batches, as runs of one
// bin found 64 values at a time: runs of every length up to a few hundred,
// bins that alternate value by value, zeros inside runs, and thousands of
// values (several batches) between two quantiles, against a reference that
// counts every value as it comes.
TEST(LogHistogram, QuantilesMatchAcrossBatchesOfValues) {
  LogHistogram h;
  std::vector<long long> want(size_t{1} << 16, 0);
  long long zeros = 0, total = 0;
  Lcg next{987654321ull};
  const auto add = [&](double v) {
    h.Add(v);
    ++total;
    if (v > 0) {
      ++want[std::bit_cast<uint64_t>(v) >> 47];
    } else {
      ++zeros;
    }
  };
  const auto check = [&](int step) {
    for (double q : {0.0, 0.1, 0.5, 0.9, 0.999}) {
      const long long target = static_cast<long long>(std::floor(q * static_cast<double>(total)));
      double expect = 0;
      long long seen = zeros;
      for (size_t b = 0; seen <= target && b < want.size(); ++b) {
        seen += want[b];
        if (seen > target) expect = std::bit_cast<double>((b << 47) | (uint64_t{1} << 46));
      }
      ASSERT_EQ(h.Quantile(q), expect) << "step " << step << " q " << q;
    }
  };
  long long until_check = 1;
  for (int step = 0; step < 4000; ++step) {
    const uint64_t r = next();
    const double a = std::ldexp(1.0 + (r % 997) / 997.0, static_cast<int>(r % 7) - 3);
    const double b = a * 1.07;  // the next bin or two
    const int kind = static_cast<int>(r % 5);
    const int length = 1 + static_cast<int>((r >> 20) % (kind == 0 ? 400 : 70));
    for (int k = 0; k < length; ++k) {
      if (kind == 1) {
        add(k % 2 == 0 ? a : b);  // alternating bins
      } else if (kind == 2 && k % 9 == 4) {
        add(0.0);  // a zero inside a run
      } else {
        add(a);
      }
      if (--until_check == 0) {
        check(step);
        // Mostly far apart (several batches), sometimes a few values.
        until_check = 1 + static_cast<long long>(next() % (next() % 3 == 0 ? 5 : 5000));
      }
    }
  }
  check(-1);
}

// Zero, negative, infinite and NaN values count as 0; the smallest and the
// largest positive finite values get bins of their own.
TEST(LogHistogram, NonPositiveAndNonFiniteValuesCountAsZero) {
  LogHistogram h;
  const double inf = std::numeric_limits<double>::infinity();
  for (double v : {0.0, -0.0, -1.0, -inf, inf, std::numeric_limits<double>::quiet_NaN()}) h.Add(v);
  EXPECT_EQ(h.count(), 6);
  EXPECT_EQ(h.Quantile(0.99), 0);  // all zeros
  for (int i = 0; i < 6; ++i) h.Add(std::numeric_limits<double>::denorm_min());
  for (int i = 0; i < 6; ++i) h.Add(std::numeric_limits<double>::max());
  EXPECT_EQ(h.count(), 18);
  EXPECT_EQ(h.Quantile(0.2), 0);
  const double lo = h.Quantile(0.5), hi = h.Quantile(0.9);
  EXPECT_GT(lo, 0);
  EXPECT_LT(lo, 1e-300);
  EXPECT_GT(hi, 1e300);
  EXPECT_TRUE(std::isfinite(hi));
}

// Static intervals separated by motion: found with the right boundaries,
// short ones dropped, no interval across a Break().
TEST(StaticDetector, FindsStaticIntervalsOfSyntheticMotion) {
  const double rate = 100;
  StaticDetectorOptions o;
  StaticDetector det(rate, o);
  std::mt19937_64 rng(8);
  std::normal_distribution<double> noise(0, 2);
  struct Seg {
    double duration;
    bool moving;
  };
  const std::vector<Seg> segs = {{50, false}, {2, true},  {6, false}, {3, true}, {0.8, false},
                                 {2, true},   {8, false}, {2, true},  {4, false}};
  double t = 0;
  std::vector<std::pair<double, double>> want;
  for (size_t s = 0; s < segs.size(); ++s) {
    double start = t;
    const int n = static_cast<int>(std::round(segs[s].duration * rate));
    for (int i = 0; i < n; ++i, t += 1 / rate) {
      if (s == 0 && i == n / 2) {
        // A discontinuity (time gap) halfway through the first interval
        // splits it in two.
        det.Break();
        want.push_back({start, t});
        start = t;
      }
      const double e = i / rate;
      double a[3];
      for (int k = 0; k < 3; ++k) {
        a[k] = 400 * (k == 2) + noise(rng) + (segs[s].moving ? 300 * std::sin(6.0 * e + k) : 0);
      }
      const double g[3] = {0, 0, 0};
      det.Add(t, a, g);
    }
    if (!segs[s].moving && segs[s].duration >= 1.0 + o.window_s) want.push_back({start, t});
  }
  const StaticDetection detection = det.Finish();
  const std::vector<StaticInterval>& found = detection.intervals;
  const double floor = detection.noise_floor;
  ASSERT_EQ(found.size(), want.size());
  for (size_t i = 0; i < want.size(); ++i) {
    // The centred window shrinks an interval by half a window at each end;
    // allow one more half window for the noise at the threshold.
    EXPECT_NEAR(found[i].t_start_s, want[i].first + o.window_s / 2, o.window_s / 2) << i;
    EXPECT_NEAR(found[i].t_end_s, want[i].second - o.window_s / 2, o.window_s / 2) << i;
  }
  // Floor: the norm of the variance vector of white noise, sqrt(3) sigma^2.
  EXPECT_NEAR(floor / (std::sqrt(3.0) * 4), 1.0, 0.3);
}

// A rate-table spin is as steady as a rest: with the turn check off the
// detector keeps it; with it on, the spin is motion and the rests stay.
TEST(StaticDetector, SpinAtConstantRateIsNotStatic) {
  const double rate = 100;
  for (const bool check : {false, true}) {
    StaticDetectorOptions o;
    if (check) o.max_turn_rate = {30, 30, 30};  // 2 deg/s at 14.375 counts/(deg/s)
    StaticDetector det(rate, o);
    std::mt19937_64 rng(3);
    std::normal_distribution<double> noise(0, 2);
    // Rest, move, spin (steady), move, rest, move, rest: 5 quiet stretches
    // of 6 s with the moves between them.
    const std::vector<double> spin_counts = {0, 0, 1437, 0, 0};  // 100 deg/s about z
    double t = 0;
    for (size_t q = 0; q < spin_counts.size(); ++q) {
      for (int i = 0; i < 600; ++i, t += 1 / rate) {
        const double a[3] = {noise(rng), noise(rng), 400 + noise(rng)};
        const double g[3] = {-37 + noise(rng), 72 + noise(rng), 99 + spin_counts[q] + noise(rng)};
        det.Add(t, a, g);
      }
      for (int i = 0; i < 200; ++i, t += 1 / rate) {
        const double e = i / rate;
        const double a[3] = {300 * std::sin(6 * e), 300 * std::cos(6 * e), 400};
        const double g[3] = {500, 0, 99};
        det.Add(t, a, g);
      }
    }
    const StaticDetection found = det.Finish();
    EXPECT_EQ(found.intervals.size(), check ? 4u : 5u) << check;
    EXPECT_EQ(found.turning, check ? 1 : 0) << check;
  }
}

// The resting level is the largest group of mutually close gyroscope means
// around each interval, wherever the group's members sit in time, and it
// follows a slow drift of the offset.
TEST(RestingIntervals, SpinsAreTurningAndDriftIsNot) {
  std::vector<std::array<double, 3>> g;
  std::vector<bool> want;
  for (int i = 0; i < 60; ++i) {
    const double drift = 0.2 * i;  // the offset drifts 12 units over the sweep
    const bool spin = i % 3 == 1;  // a third of the intervals spin
    g.push_back({drift + (spin ? 100.0 * (1 + i % 4) : 0.0), 5, -3});
    want.push_back(!spin);
  }
  EXPECT_EQ(RestingIntervals(g, {10, 10, 10}, 10), want);
  // Not checked: everything rests.
  EXPECT_EQ(RestingIntervals(g, {0, 0, 0}, 10), std::vector<bool>(g.size(), true));
  EXPECT_TRUE(RestingIntervals({}, {10, 10, 10}, 10).empty());
}

}  // namespace
}  // namespace chambercal::ingest
