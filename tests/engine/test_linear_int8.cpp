// The INT8 linear layer (engine/kernels/linear_int8.h). Quantisation: per-row symmetric scales, every weight
// within scale / 2 of its dequantised value, the row's largest weight at +-127, zero rows zero. The kernels: on
// small integers (rows whose largest |w| is 127, so scale 1 and q = w exactly; x in -8..8, in <= 9216, every sum
// below 2^24) each ISA's rows (AVX-512, AVX2, the plain loop) must EQUAL the exact sums whatever their order;
// on random floats the layer stays within the FP32 summation bound of the dequantised weights' product, and
// within sum_k |x_k| * scale_j / 2 (plus that) of the FP32 layer.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/linear_int8.h"
#include "engine/random.h"
#include "engine/threading.h"

namespace omniloc::kernels {
namespace {

struct Shape {
  int64_t out, in, batch;
};

// Outputs over one 64-block and over the 1 MB threading threshold (1200 x 1000), widths around the 8-, 16- and
// 32-wide steps, batches around the 8-image group.
const std::vector<Shape> kShapes = {{1, 1, 1},  {3, 15, 2},  {65, 16, 1},   {7, 17, 3},      {130, 33, 8}, {5, 47, 9},
                                    {9, 64, 11}, {4, 7, 1},  {1200, 1000, 1}, {1200, 1000, 5}, {40, 9216, 2}};

TEST(LinearInt8, QuantisationIsPerRowSymmetricWithinHalfAStep) {
  Rng rng(5);
  const int64_t out = 4, in = 37;
  std::vector<float> w(static_cast<size_t>(out * in));
  for (float& v : w) v = rng.uniform(-2.0f, 2.0f);
  for (int64_t k = 0; k < in; ++k) w[static_cast<size_t>(2 * in + k)] = 0.0f;  // an all-zero row
  w[static_cast<size_t>(3 * in + 5)] = -7.5f;                               // a row led by a negative weight
  const LinearWeightsInt8 q(w.data(), out, in);
  ASSERT_EQ(q.out_features(), out);
  ASSERT_EQ(q.in_features(), in);
  for (int64_t j = 0; j < out; ++j) {
    float peak = 0;
    for (int64_t k = 0; k < in; ++k) peak = std::max(peak, std::fabs(w[static_cast<size_t>(j * in + k)]));
    EXPECT_FLOAT_EQ(q.scales()[j], peak / 127.0f) << j;
    int largest = 0;
    for (int64_t k = 0; k < in; ++k) {
      const int8_t v = q.data()[j * in + k];
      largest = std::max(largest, std::abs(int(v)));
      EXPECT_LE(std::fabs(w[static_cast<size_t>(j * in + k)] - q.scales()[j] * v), q.scales()[j] / 2 * (1 + 1e-6f))
          << j << "," << k;
    }
    EXPECT_EQ(largest, j == 2 ? 0 : 127) << j;
  }
  EXPECT_EQ(q.data()[3 * in + 5], -127);
  std::vector<float> bad(w);
  bad[3] = std::numeric_limits<float>::infinity();
  EXPECT_THROW(LinearWeightsInt8(bad.data(), out, in), std::invalid_argument);
  EXPECT_THROW(LinearWeightsInt8(w.data(), out, 0), std::invalid_argument);
  std::vector<float> y(4);
  EXPECT_THROW(linear_forward_int8(LinearWeightsInt8(), w.data(), 1, nullptr, y.data()), std::invalid_argument);
}

TEST(LinearInt8, EveryIsaEqualsTheExactSumsOnSmallIntegers) {
  Rng rng(6);
  for (const Shape& s : kShapes) {
    std::vector<float> w(static_cast<size_t>(s.out * s.in)), x(static_cast<size_t>(s.batch * s.in));
    for (float& v : w) v = float(rng.uniform_int(255) - 127);
    for (int64_t j = 0; j < s.out; ++j) w[static_cast<size_t>(j * s.in + rng.uniform_int(s.in))] = 127.0f;  // scale 1
    for (float& v : x) v = float(rng.uniform_int(17) - 8);
    std::vector<float> bias(static_cast<size_t>(s.out));
    for (float& v : bias) v = float(rng.uniform_int(9) - 4);
    const LinearWeightsInt8 q(w.data(), s.out, s.in);
    std::vector<float> want(static_cast<size_t>(s.batch * s.out));
    for (int64_t b = 0; b < s.batch; ++b)
      for (int64_t j = 0; j < s.out; ++j) {
        double acc = 0;
        for (int64_t k = 0; k < s.in; ++k) acc += double(x[b * s.in + k]) * w[j * s.in + k];
        want[static_cast<size_t>(b * s.out + j)] = float(acc) + bias[static_cast<size_t>(j)];
      }
    for (Isa isa : supported_isas()) {
      ScopedIsa scoped(isa);
      for (int threads : {1, 2}) {
        ScopedNumThreads nt(threads);
        std::vector<float> y(want.size(), NAN);
        linear_forward_int8(q, x.data(), s.batch, bias.data(), y.data());
        ASSERT_EQ(y, want) << s.out << "x" << s.in << " batch " << s.batch << " " << isa_name(isa) << " threads "
                           << threads;
      }
    }
  }
}

TEST(LinearInt8, RandomFloatsWithinTheQuantisationBoundOfFp32) {
  Rng rng(7);
  for (const Shape& s : kShapes) {
    std::vector<float> w(static_cast<size_t>(s.out * s.in)), x(static_cast<size_t>(s.batch * s.in));
    for (float& v : w) v = rng.uniform(-0.05f, 0.05f);
    for (float& v : x) v = rng.uniform(-1.0f, 1.0f);
    const LinearWeightsInt8 q(w.data(), s.out, s.in);
    std::vector<float> y(static_cast<size_t>(s.batch * s.out));
    linear_forward_int8(q, x.data(), s.batch, nullptr, y.data());
    for (int64_t b = 0; b < s.batch; ++b)
      for (int64_t j = 0; j < s.out; ++j) {
        double exact = 0, dequantised = 0, magnitude = 0, abs_x = 0;
        const float scale = q.scales()[j];
        for (int64_t k = 0; k < s.in; ++k) {
          const double xv = x[b * s.in + k];
          exact += xv * w[j * s.in + k];
          dequantised += xv * scale * q.data()[j * s.in + k];
          magnitude += std::fabs(xv * scale * q.data()[j * s.in + k]);
          abs_x += std::fabs(xv);
        }
        const double got = y[static_cast<size_t>(b * s.out + j)];
        // FP32 sums of the in products and the scale's multiply: (in + 2) * 2^-24 of the terms' magnitude.
        const double rounding = (s.in + 2) * std::ldexp(1.0, -24) * magnitude;
        ASSERT_NEAR(got, dequantised, rounding) << s.out << "x" << s.in << " b " << b << " j " << j;
        ASSERT_NEAR(got, exact, abs_x * scale / 2 + rounding) << s.out << "x" << s.in << " b " << b << " j " << j;
      }
  }
}

TEST(LinearInt8, SwitchIsAGlobalOptIn) {
  const bool was = linear_int8_enabled();
  set_linear_int8(true);
  EXPECT_TRUE(linear_int8_enabled());
  set_linear_int8(false);
  EXPECT_FALSE(linear_int8_enabled());
  set_linear_int8(was);
}

}  // namespace
}  // namespace omniloc::kernels
