// Deterministic random numbers: the same seed gives the same stream on every machine and thread count.
// (std::normal_distribution is implementation-defined, so the transforms are written out here.)
#pragma once

#include <cstdint>

namespace omniloc {

class Rng {
 public:
  explicit Rng(uint64_t seed = 0x5eed) { seed_with(seed); }
  void seed_with(uint64_t seed);
  uint64_t next_u64();                       // xoshiro256**
  uint32_t next_u32() { return static_cast<uint32_t>(next_u64() >> 32); }
  double uniform01();                        // [0, 1), 53 random bits
  float uniform(float low, float high);      // [low, high)
  float normal(float mean = 0.0f, float stddev = 1.0f);  // Box-Muller
  int64_t uniform_int(int64_t n);            // [0, n), unbiased
  bool bernoulli(double p) { return uniform01() < p; }
  // An independent stream derived from this one (for per-worker generators).
  Rng split();

 private:
  uint64_t s_[4];
  bool has_spare_ = false;
  double spare_ = 0.0;
};

}  // namespace omniloc
