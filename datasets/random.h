// Portable pseudo-random numbers for the simulator.
//
// std::mt19937_64's sequence is fixed by the standard, but the distributions
// (std::normal_distribution, std::uniform_real_distribution) are not: their
// algorithms differ between standard libraries. The simulator therefore draws
// its uniforms and normals here, from the raw 64-bit engine output, so that a
// seed gives the same sweep with any conforming compiler. The normal deviates
// use Marsaglia's polar method, which needs only std::log and std::sqrt;
// std::sqrt is exactly rounded (IEEE 754) and glibc's std::log is correctly
// rounded in practice, so the bytes agree across x86-64 / AArch64 builds that
// use glibc.
#pragma once

#include <cstdint>
#include <random>

namespace chambercal {

// SplitMix64 finaliser: decorrelates nearby seeds and derives sub-streams.
uint64_t SimMixSeed(uint64_t seed, uint64_t stream);

class SimRng {
 public:
  // One stream per (seed, stream) pair; streams are independent for practical purposes.
  explicit SimRng(uint64_t seed, uint64_t stream = 0);

  uint64_t NextU64() { return engine_(); }
  // Uniform on [0, 1) with 53 random bits.
  double Uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  // Uniform on [lo, hi).
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // +1 or -1 with equal probability.
  double Sign() { return (engine_() >> 63) != 0 ? 1.0 : -1.0; }
  // Standard normal deviate (Marsaglia polar method, pairs cached).
  double Normal();

 private:
  std::mt19937_64 engine_;
  double spare_ = 0;
  bool has_spare_ = false;
};

}  // namespace chambercal
