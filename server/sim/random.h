#pragma once
// Seeded randomness for the simulator (docs/simulator.md, "Determinism").
//
// Two kinds of stream:
//   - Rng: a sequential stream, std::mt19937_64 seeded from a derived seed. Each
//     sensor owns one and draws from it in capture order, so its output does not
//     depend on how the simulator is stepped.
//   - SplitMix64: a cheap counter-based stream for random access, used for scene
//     parameters keyed by (seed, bystander, time slot) so that the scene is a pure
//     function of time.
// The distributions are written out here rather than taken from <random>: the
// standard library's distributions are implementation-defined, the engines are
// not, so a seed gives the same numbers with libstdc++ and libc++.
//
// Not thread-safe (a stream is state); DeriveSeed is a pure function.

#include <cmath>
#include <cstdint>
#include <random>

namespace tether::sim {

inline constexpr double kPi = 3.14159265358979323846;

// The SplitMix64 output function (Steele, Lea and Flood, 2014): a bijective
// 64-bit mixer with good avalanche.
inline uint64_t MixBits(uint64_t z) {
  z += 0x9E3779B97F4A7C15ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

// A seed for an independent stream, derived from the master seed and up to
// three labels (stream id, person index, slot index ...).
inline uint64_t DeriveSeed(uint64_t seed, uint64_t a, uint64_t b = 0, uint64_t c = 0) {
  uint64_t h = MixBits(seed);
  h = MixBits(h ^ a);
  h = MixBits(h ^ b);
  return MixBits(h ^ c);
}

// Top 53 bits of `bits` as a double in [0, 1).
inline double BitsToUnit(uint64_t bits) {
  return static_cast<double>(bits >> 11) * (1.0 / 9007199254740992.0);  // 2^-53
}

// A sequential random stream: std::mt19937_64 with portable distributions.
class Rng {
 public:
  explicit Rng(uint64_t seed) : engine_(seed) {}

  double Uniform() { return BitsToUnit(engine_()); }  // [0, 1)
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  bool Bernoulli(double p) { return Uniform() < p; }
  // Standard normal by Box-Muller (two uniforms per value, no cached state).
  double Gaussian() {
    const double u1 = 1.0 - Uniform();  // (0, 1]
    const double u2 = Uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * kPi * u2);
  }
  double Gaussian(double mean, double sigma) { return mean + sigma * Gaussian(); }

 private:
  std::mt19937_64 engine_;
};

// A counter-based stream (SplitMix64) for random access by key.
class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed) : state_(seed) {}
  uint64_t Next() {
    const uint64_t z = MixBits(state_);
    state_ += 0x9E3779B97F4A7C15ULL;
    return z;
  }
  double Uniform() { return BitsToUnit(Next()); }  // [0, 1)
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }

 private:
  uint64_t state_;
};

}  // namespace tether::sim
