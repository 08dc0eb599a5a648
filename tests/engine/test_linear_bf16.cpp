// The BF16 linear layer (engine/kernels/linear_bf16.h) against a double reference on the rounded weights. On
// small integers (-8..8, in <= 1000) every bfloat16 weight is exact and every sum exact in float, so each
// kernel (AVX-512 and the plain loop) must EQUAL the reference whatever its order; random floats must stay
// within the FP32 summation bound (in + 2) * 2^-24 * sum |x| |w|.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/linear_bf16.h"
#include "engine/random.h"
#include "engine/threading.h"

namespace omniloc::kernels {
namespace {

struct Shape {
  int64_t out, in, batch;
};

// Outputs over one 64-block and over the 1 MB threading threshold (600 x 1000), widths around the 16- and
// 32-wide steps, batches around the 8-image group.
const std::vector<Shape> kShapes = {{1, 1, 1},   {3, 15, 2},  {65, 16, 1},  {7, 17, 3},   {130, 33, 8},
                                    {5, 47, 9},  {9, 64, 11}, {600, 1000, 1}, {600, 1000, 5}, {40, 9216, 2}};

void check(bool integers) {
  Rng rng(integers ? 3 : 4);
  auto value = [&] { return integers ? float(rng.uniform_int(17) - 8) : rng.uniform(-1.0f, 1.0f); };
  for (const Shape& s : kShapes) {
    std::vector<float> w(static_cast<size_t>(s.out * s.in)), x(static_cast<size_t>(s.batch * s.in)),
        bias(static_cast<size_t>(s.out)), y(static_cast<size_t>(s.batch * s.out));
    for (auto* v : {&w, &x, &bias})
      for (float& f : *v) f = value();
    const LinearWeightsBf16 packed(w.data(), s.out, s.in);
    linear_forward_bf16(packed, x.data(), s.batch, bias.data(), y.data());
    for (int64_t b = 0; b < s.batch; ++b)
      for (int64_t j = 0; j < s.out; ++j) {
        double want = bias[j], abs_sum = 0;
        for (int64_t k = 0; k < s.in; ++k) {
          const double t = double(x[b * s.in + k]) * round_to_bf16(w[j * s.in + k]);
          want += t;
          abs_sum += std::abs(t);
        }
        const double got = y[b * s.out + j];
        const std::string where = std::to_string(s.out) + "x" + std::to_string(s.in) + " batch " +
                                  std::to_string(s.batch) + " at " + std::to_string(b) + "," + std::to_string(j) +
                                  ", " + isa_name(active_isa()) + ", " + std::to_string(num_threads()) + " threads";
        if (integers) {
          ASSERT_EQ(got, want) << where;
        } else {
          const double bound = (s.in + 2) * std::ldexp(1.0, -24) * (abs_sum + std::abs(bias[j]));
          ASSERT_LE(std::abs(got - want), bound) << where;
        }
      }
  }
}

TEST(LinearBf16, EveryKernelMatchesTheRoundedReference) {
  std::vector<Isa> isas = {Isa::Scalar};
  if (best_supported_isa() == Isa::Avx512) isas.push_back(Isa::Avx512);
  for (Isa isa : isas) {
    ScopedIsa scoped(isa);
    for (int threads : {1, 2}) {
      ScopedNumThreads nt(threads);
      check(true);
      check(false);
    }
  }
}

TEST(LinearBf16, RefusesABadShape) {
  const float w[2] = {1, 2};
  EXPECT_THROW(LinearWeightsBf16(w, 1, 0), std::invalid_argument);
  EXPECT_THROW(linear_forward_bf16(LinearWeightsBf16(), w, 1, nullptr, nullptr), std::invalid_argument);
}

}  // namespace
}  // namespace omniloc::kernels
