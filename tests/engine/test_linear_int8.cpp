// The W8A8 linear layer (engine/kernels/linear_int8.h). Weight quantisation: per-row symmetric scales, every
// weight within scale / 2 of its dequantised value, the row's largest weight at +-127, zero rows zero. Input
// quantisation: per image and group of 64, the same with the group's largest |x|, zeros past the row's end, the
// offsets -128 times each 4 inputs' sum, a non-finite input making its image's outputs NaN. The kernels: on small
// integers made exact (every weight row's and input group's largest |value| 127, so both scales are 1 and q, p
// are the values themselves; the other inputs in -8..8, so every partial sum stays below 2^24) each ISA's rows
// (AVX-512 VNNI, AVX2, the plain loop) must EQUAL the exact sums whatever their order; on random floats the layer
// stays within the FP32 summation bound of the dequantised product, and within the two quantisations' bound of
// the FP32 layer.
#include <gtest/gtest.h>

#include <algorithm>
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

TEST(LinearInt8, InputsArePerGroupOf64SymmetricWithOffsetsAndPadding) {
  using namespace linear_int8_detail;
  Rng rng(8);
  const int64_t batch = 2, in = 150, padded = 192, groups = 3;
  std::vector<float> x(static_cast<size_t>(batch * in));
  for (float& v : x) v = rng.uniform(-3.0f, 3.0f);
  for (int64_t k = 64; k < 128; ++k) x[static_cast<size_t>(in + k)] = 0.0f;  // image 1's group 1 all zero
  std::vector<int8_t> p(static_cast<size_t>(batch * padded), 99);
  std::vector<float> t(static_cast<size_t>(batch * groups), -1.0f);
  std::vector<int32_t> offset(static_cast<size_t>(batch * padded / 4), 7);
  quantise_inputs(x.data(), batch, in, p.data(), t.data(), offset.data());
  for (int64_t b = 0; b < batch; ++b) {
    for (int64_t g = 0; g < groups; ++g) {
      float peak = 0;
      for (int64_t k = g * 64; k < std::min(in, (g + 1) * 64); ++k) peak = std::max(peak, std::fabs(x[b * in + k]));
      EXPECT_FLOAT_EQ(t[static_cast<size_t>(b * groups + g)], peak / 127.0f) << b << "," << g;
    }
    for (int64_t k = 0; k < padded; ++k) {
      const int8_t v = p[static_cast<size_t>(b * padded + k)];
      if (k >= in) {
        EXPECT_EQ(v, 0) << k;
        continue;
      }
      const float scale = t[static_cast<size_t>(b * groups + k / 64)];
      EXPECT_LE(std::abs(int(v)), 127);
      EXPECT_LE(std::fabs(x[b * in + k] - scale * v), scale / 2 * (1 + 1e-6f)) << b << "," << k;
    }
    for (int64_t l = 0; l < padded / 4; ++l) {
      const int8_t* q = p.data() + b * padded + 4 * l;
      EXPECT_EQ(offset[static_cast<size_t>(b * padded / 4 + l)], -128 * (q[0] + q[1] + q[2] + q[3])) << l;
    }
  }
  EXPECT_EQ(t[static_cast<size_t>(groups + 1)], 0.0f);
  // A NaN or an infinity: NaN outputs for its image only.
  const int64_t out = 70;
  std::vector<float> w(static_cast<size_t>(out * in));
  for (float& v : w) v = rng.uniform(-1.0f, 1.0f);
  const LinearWeightsInt8 q(w.data(), out, in);
  for (const float bad : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()})
    for (Isa isa : supported_isas()) {
      ScopedIsa scoped(isa);
      std::vector<float> xb(x);
      xb[static_cast<size_t>(in + 100)] = bad;
      std::vector<float> y(static_cast<size_t>(batch * out));
      linear_forward_int8(q, xb.data(), batch, nullptr, y.data());
      for (int64_t j = 0; j < out; ++j) {
        EXPECT_TRUE(std::isfinite(y[static_cast<size_t>(j)])) << isa_name(isa) << " " << j;
        EXPECT_TRUE(std::isnan(y[static_cast<size_t>(out + j)])) << isa_name(isa) << " " << j;
      }
    }
}

// Every ISA's quantisation (AVX-512's vectors, the plain loops elsewhere) gives the plain loops' bits: scales, bytes
// and offsets, for widths around the 16- and 64-wide steps, several images, an all-zero group, values on rounding
// ties, and non-finite inputs.
TEST(LinearInt8, EveryIsaQuantisesToThePlainBits) {
  using namespace linear_int8_detail;
  Rng rng(9);
  for (const int64_t in : {1, 15, 16, 17, 63, 64, 65, 150, 4096, 9216})
    for (const int64_t batch : {1, 3}) {
      std::vector<float> x(static_cast<size_t>(batch * in));
      for (float& v : x) v = rng.uniform(-5.0f, 5.0f);
      if (in >= 128)
        for (int64_t k = 64; k < 128; ++k) x[static_cast<size_t>(k)] = 0.0f;  // an all-zero group
      if (in >= 64) {
        x[0] = 127.0f;  // scale 1 for group 0: the other inputs on halves are ties
        for (int64_t k = 1; k < 20; ++k) x[static_cast<size_t>(k)] = static_cast<float>(k) - 9.5f;
      }
      if (batch == 3) {
        x[static_cast<size_t>(in + in / 2)] = std::numeric_limits<float>::quiet_NaN();
        x[static_cast<size_t>(2 * in)] = -std::numeric_limits<float>::infinity();
      }
      const int64_t padded = (in + 63) / 64 * 64;
      std::vector<int8_t> p0(static_cast<size_t>(batch * padded)), p1(p0.size(), 99);
      std::vector<float> t0(static_cast<size_t>(batch * padded / 64)), t1(t0.size(), -1.0f);
      std::vector<int32_t> o0(static_cast<size_t>(batch * padded / 4)), o1(o0.size(), 7);
      quantise_inputs(x.data(), batch, in, p0.data(), t0.data(), o0.data());
      for (Isa isa : supported_isas()) {
        SCOPED_TRACE(std::string(isa_name(isa)) + " in " + std::to_string(in) + " batch " + std::to_string(batch));
        quantise_for(isa)(x.data(), batch, in, p1.data(), t1.data(), o1.data());
        EXPECT_EQ(p1, p0);
        EXPECT_EQ(o1, o0);
        for (size_t i = 0; i < t0.size(); ++i) {
          if (std::isnan(t0[i])) EXPECT_TRUE(std::isnan(t1[i])) << "group " << i;
          else EXPECT_EQ(t1[i], t0[i]) << "group " << i;
        }
        std::fill(p1.begin(), p1.end(), 99), std::fill(t1.begin(), t1.end(), -1.0f), std::fill(o1.begin(), o1.end(), 7);
      }
    }
}

TEST(LinearInt8, EveryIsaEqualsTheExactSumsOnSmallIntegers) {
  Rng rng(6);
  for (const Shape& s : kShapes) {
    std::vector<float> w(static_cast<size_t>(s.out * s.in)), x(static_cast<size_t>(s.batch * s.in));
    for (float& v : w) v = float(rng.uniform_int(255) - 127);
    for (int64_t j = 0; j < s.out; ++j) w[static_cast<size_t>(j * s.in + rng.uniform_int(s.in))] = 127.0f;  // scale 1
    for (float& v : x) v = float(rng.uniform_int(17) - 8);
    for (int64_t b = 0; b < s.batch; ++b)  // every input group's scale 1
      for (int64_t k0 = 0; k0 < s.in; k0 += 64) {
        const int64_t n = std::min<int64_t>(64, s.in - k0);
        x[static_cast<size_t>(b * s.in + k0 + rng.uniform_int(n))] = rng.uniform_int(2) ? 127.0f : -127.0f;
      }
    std::vector<float> bias(static_cast<size_t>(s.out));
    for (float& v : bias) v = float(rng.uniform_int(9) - 4);
    const LinearWeightsInt8 q(w.data(), s.out, s.in);
    std::vector<float> want(static_cast<size_t>(s.batch * s.out));
    for (int64_t b = 0; b < s.batch; ++b)
      for (int64_t j = 0; j < s.out; ++j) {
        double acc = 0;
        for (int64_t k = 0; k < s.in; ++k) acc += double(x[b * s.in + k]) * w[j * s.in + k];
        ASSERT_LT(std::fabs(acc), 1 << 24);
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
    const int64_t padded = (s.in + 63) / 64 * 64, groups = padded / 64;
    std::vector<int8_t> p(static_cast<size_t>(s.batch * padded));
    std::vector<float> t(static_cast<size_t>(s.batch * groups));
    std::vector<int32_t> offset(static_cast<size_t>(s.batch * padded / 4));
    linear_int8_detail::quantise_inputs(x.data(), s.batch, s.in, p.data(), t.data(), offset.data());
    for (Isa isa : supported_isas()) {
      ScopedIsa scoped(isa);
      std::vector<float> y(static_cast<size_t>(s.batch * s.out));
      linear_forward_int8(q, x.data(), s.batch, nullptr, y.data());
      for (int64_t b = 0; b < s.batch; ++b)
        for (int64_t j = 0; j < s.out; ++j) {
          double exact = 0, dequantised = 0, magnitude = 0, bound = 0;
          const double scale = q.scales()[j];
          for (int64_t k = 0; k < s.in; ++k) {
            const double xv = x[b * s.in + k], wv = w[j * s.in + k], tg = t[b * groups + k / 64];
            const double product = scale * q.data()[j * s.in + k] * tg * p[b * padded + k];
            exact += xv * wv;
            dequantised += product;
            magnitude += std::fabs(product);
            // (w + e_w)(x + e_x) - w x, |e_w| <= scale / 2, |e_x| <= t / 2
            bound += std::fabs(wv) * tg / 2 + scale / 2 * std::fabs(xv) + scale * tg / 4;
          }
          const double got = y[static_cast<size_t>(b * s.out + j)];
          // FP32: the groups' sums, the lanes' fold and two multiplies: (in + 3) * 2^-24 of the terms' magnitude.
          const double rounding = (s.in + 3) * std::ldexp(1.0, -24) * magnitude;
          ASSERT_NEAR(got, dequantised, rounding)
              << s.out << "x" << s.in << " b " << b << " j " << j << " " << isa_name(isa);
          ASSERT_NEAR(got, exact, bound + rounding)
              << s.out << "x" << s.in << " b " << b << " j " << j << " " << isa_name(isa);
        }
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
