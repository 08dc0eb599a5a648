// engine/kernels/distance.h: every ISA's squared distance equals the reference bit for bit (one order of
// operations everywhere), on random floats of mixed magnitudes at lengths around the 16-lane groups, the
// AVX-512 8-lane halves and the AVX2 4-lane quarters; and the reference agrees with an exact long-double sum
// within the bound of its n rounded products and sums.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/distance.h"
#include "engine/random.h"

namespace omniloc::kernels {
namespace {

std::vector<float> random_floats(int64_t n, Rng& rng) {
  std::vector<float> v(static_cast<size_t>(n));
  for (float& x : v) x = rng.uniform(-1.0f, 1.0f) * std::ldexp(1.0f, static_cast<int>(rng.uniform_int(9)) - 4);
  return v;
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

TEST(SquaredDistance, EveryIsaGivesTheReferencesBits) {
  Rng rng(41);
  for (int64_t n : {0, 1, 3, 4, 5, 7, 8, 9, 12, 15, 16, 17, 20, 24, 31, 32, 33, 100, 960, 1280, 9216, 9217}) {
    const std::vector<float> a = random_floats(n, rng), b = random_floats(n, rng);
    const double want = distance_detail::squared_distance_reference(a.data(), b.data(), n);
    for (Isa isa : supported_isas()) {
      ScopedIsa scoped(isa);
      const double got = squared_distance_f64(a.data(), b.data(), n);
      EXPECT_TRUE(same_bits(got, want)) << "n " << n << " " << isa_name(isa) << ": " << got << " vs " << want;
    }
  }
}

TEST(SquaredDistance, ReferenceWithinItsRoundingBound) {
  Rng rng(42);
  for (int64_t n : {1, 16, 1000, 9216}) {
    const std::vector<float> a = random_floats(n, rng), b = random_floats(n, rng);
    long double exact = 0;
    for (int64_t k = 0; k < n; ++k) {
      const long double d = static_cast<long double>(a[k]) - b[k];
      exact += d * d;
    }
    const double got = distance_detail::squared_distance_reference(a.data(), b.data(), n);
    // n differences, n products and at most n sums rounded in double, each by at most 2^-53 relative, of terms
    // and partial sums no larger than the total (all terms are non-negative; a rounded difference counts twice
    // in its square).
    EXPECT_NEAR(got, static_cast<double>(exact), 4.0 * n * std::ldexp(1.0, -53) * static_cast<double>(exact)) << n;
  }
  EXPECT_EQ(distance_detail::squared_distance_reference(nullptr, nullptr, 0), 0.0);
}

}  // namespace
}  // namespace omniloc::kernels
