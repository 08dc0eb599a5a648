// The direct pointwise kernel (conv2d_pointwise.h) and the fused activations (ConvActivation::Hardswish on every
// algorithm) against the scalar reference: conv2d_forward_reference, then the element-wise ops' own reference
// (kernels::unary_reference), exactly on small integers for every ISA and 1 and 2 threads. Exact because every
// product and sum of integers in -3..3 over K <= 512 terms is an integer below 2^24, and the fused activations
// do the reference's operations in its order (IEEE add, mul, div and comparisons are correctly rounded).
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_pointwise.h"
#include "engine/kernels/conv2d_reference.h"
#include "engine/kernels/conv2d_winograd.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/pointwise.h"
#include "engine/random.h"
#include "engine/threading.h"

namespace omniloc {
namespace {

using kernels::ConvActivation;
using kernels::ConvAlgorithm;
using kernels::ConvGeometry;

ConvGeometry geom(int64_t n, int64_t cin, int64_t h, int64_t w, int64_t cout, int64_t k = 1, int64_t stride = 1,
                  int64_t pad = 0, int64_t groups = 1) {
  ConvGeometry g;
  g.batch = n, g.in_channels = cin, g.in_h = h, g.in_w = w, g.out_channels = cout;
  g.kernel_h = g.kernel_w = k;
  g.stride_h = g.stride_w = stride;
  g.pad_h = g.pad_w = pad;
  g.groups = groups;
  return g;
}

std::vector<float> small_ints(int64_t n, Rng& rng) {
  std::vector<float> v(static_cast<size_t>(n));
  for (auto& x : v) x = static_cast<float>(rng.uniform_int(7) - 3);
  return v;
}

float activate(ConvActivation act, float v) {
  switch (act) {
    case ConvActivation::None: return v;
    case ConvActivation::Relu: return kernels::unary_reference(kernels::Unary::Relu, v);
    case ConvActivation::Hardswish: return kernels::unary_reference(kernels::Unary::Hardswish, v);
    case ConvActivation::Silu: return kernels::unary_reference(kernels::Unary::Silu, v);  // test_silu_fused.cpp
  }
  return v;
}

// act(reference conv + bias + residual), residual optional.
std::vector<float> expected(const ConvGeometry& g, const std::vector<float>& x, const std::vector<float>& w,
                            const float* bias, const float* residual, ConvActivation act) {
  std::vector<float> y(static_cast<size_t>(g.batch * g.out_channels * g.out_h() * g.out_w()));
  kernels::conv2d_forward_reference<float>(g, x.data(), w.data(), bias, y.data());
  for (size_t i = 0; i < y.size(); ++i) y[i] = activate(act, residual ? y[i] + residual[i] : y[i]);
  return y;
}

// Pixel counts around the vector widths (8, 16) and the 4-vector blocks (64), one pixel, odd channel counts,
// output channel counts that leave every remainder of the 6-row tile, K from 1 to the kernel's 512, enough
// work for two threads; and maps with too few pixel blocks to share, where two threads split the output
// channels too (MobileNetV3-L's 4x16 expansion 160 -> 960: one block; 150 pixels: three items, 130 channels in
// groups of 66 and 64).
std::vector<ConvGeometry> pointwise_cases() {
  return {geom(1, 16, 5, 37, 64), geom(1, 3, 1, 1, 5),     geom(2, 24, 4, 33, 72),  geom(1, 1, 1, 17, 1),
          geom(1, 40, 3, 7, 120), geom(1, 128, 2, 70, 24), geom(3, 7, 3, 11, 13),   geom(1, 72, 16, 64, 40),
          geom(1, 512, 2, 9, 9),  geom(1, 16, 64, 64, 16), geom(2, 5, 1, 8, 11),    geom(1, 9, 1, 15, 7),
          geom(1, 33, 2, 24, 2),  geom(1, 6, 1, 63, 3),    geom(1, 20, 1, 80, 10),  geom(1, 129, 3, 5, 8),
          geom(1, 160, 4, 16, 960), geom(1, 64, 3, 50, 130)};
}

TEST(ConvPointwiseDirect, EqualsTheReferenceExactlyOnSmallIntegersForEveryIsa) {
  Rng rng(21);
  for (const ConvGeometry& g : pointwise_cases()) {
    const int64_t px = g.in_h * g.in_w, ny = g.batch * g.out_channels * px;
    const auto x = small_ints(g.batch * g.in_channels * px, rng), w = small_ints(g.out_channels * g.in_channels, rng);
    const auto b = small_ints(g.out_channels, rng), res = small_ints(ny, rng);
    for (ConvActivation act : {ConvActivation::None, ConvActivation::Relu, ConvActivation::Hardswish})
      for (bool with_bias : {false, true})
        for (bool with_res : {false, true}) {
          const auto ref = expected(g, x, w, with_bias ? b.data() : nullptr, with_res ? res.data() : nullptr, act);
          for (kernels::Isa isa : kernels::supported_isas()) {
            kernels::ScopedIsa scoped(isa);
            for (int threads : {1, 2}) {
              ScopedNumThreads scoped_threads(threads);
              SCOPED_TRACE(g.to_string() + " " + kernels::conv_activation_name(act) + " bias " +
                           std::to_string(with_bias) + " residual " + std::to_string(with_res) + " isa " +
                           kernels::isa_name(isa) + " threads " + std::to_string(threads));
              std::vector<float> y(static_cast<size_t>(ny), NAN);
              kernels::pointwise_direct_forward({.batch = g.batch, .in_channels = g.in_channels,
                                                 .out_channels = g.out_channels, .pixels = px, .x = x.data(),
                                                 .w = w.data(), .bias = with_bias ? b.data() : nullptr,
                                                 .residual = with_res ? res.data() : nullptr, .y = y.data(),
                                                 .activation = act});
              ASSERT_EQ(y, ref);
            }
          }
        }
  }
}

// The inference dispatch: pack_conv_weights keeps the plain weights for the direct kernel up to
// kPointwiseDirectMaxK input channels (and GEMM panels beyond), and conv2d_forward_packed runs it with no other
// copy of the weights (w = null), SE-style single pixels included.
TEST(ConvPointwiseDirect, PackedInferencePathChoosesItAndEqualsTheReference) {
  Rng rng(22);
  std::vector<ConvGeometry> cases = pointwise_cases();
  cases.push_back(geom(2, 96, 1, 1, 24));  // an SE block's 1x1 conv on a pooled vector
  cases.push_back(geom(1, 72, 1, 1, 24));
  for (const ConvGeometry& g : cases) {
    const int64_t px = g.in_h * g.in_w, ny = g.batch * g.out_channels * px;
    const auto x = small_ints(g.batch * g.in_channels * px, rng), w = small_ints(g.out_channels * g.in_channels, rng);
    const auto b = small_ints(g.out_channels, rng), res = small_ints(ny, rng);
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      const kernels::PackedConvWeights packed = kernels::pack_conv_weights(g, w.data());
      EXPECT_EQ(packed.pointwise_direct.empty(), g.in_channels > kernels::kPointwiseDirectMaxK) << g.to_string();
      EXPECT_TRUE(packed.holds_weights());
      for (ConvActivation act : {ConvActivation::None, ConvActivation::Relu, ConvActivation::Hardswish})
        for (bool with_res : {false, true}) {
          SCOPED_TRACE(g.to_string() + " " + kernels::conv_activation_name(act) + " residual " +
                       std::to_string(with_res) + " isa " + kernels::isa_name(isa));
          std::vector<float> y(static_cast<size_t>(ny), NAN);
          kernels::conv2d_forward_packed(g, x.data(), packed, nullptr, b.data(), y.data(), act,
                                         with_res ? res.data() : nullptr);
          ASSERT_EQ(y, expected(g, x, w, b.data(), with_res ? res.data() : nullptr, act));
        }
    }
  }
}

// Hardswish on every algorithm, fused or as a pass after the store: conv2d_forward with each algorithm that can
// run the shape, and the packed inference path with and without a residual.
TEST(ConvActivations, HardswishOnEveryAlgorithmEqualsTheReferenceExactlyOnSmallIntegers) {
  const kernels::ScopedWinogradF4 f2_only(false);  // exactness is F(2x2)'s (test_conv2d_winograd.cpp)
  Rng rng(23);
  const std::vector<ConvGeometry> cases = {
      geom(1, 3, 13, 37, 16, 3, 2, 1),     // the stem: im2col + GEMM
      geom(1, 24, 9, 21, 24, 5, 2, 2, 24),  // depthwise 5x5 stride 2, odd sizes
      geom(2, 17, 6, 35, 17, 3, 1, 1, 17),  // depthwise 3x3, rows blocked
      geom(1, 32, 7, 18, 32, 3, 1, 1),      // Winograd (>= 16 channels in and out)
      geom(1, 16, 6, 13, 32, 3, 1, 1, 4),   // grouped
      geom(1, 200, 4, 16, 40),              // pointwise through the GEMM (K > kPointwiseDirectMaxK)
      geom(1, 24, 4, 19, 40),               // pointwise, direct
  };
  for (const ConvGeometry& g : cases) {
    const int64_t nx = g.batch * g.in_channels * g.in_h * g.in_w;
    const int64_t ny = g.batch * g.out_channels * g.out_h() * g.out_w();
    const auto x = small_ints(nx, rng), w = small_ints(g.out_channels * g.in_per_group() * g.kernel_area(), rng);
    const auto b = small_ints(g.out_channels, rng), res = small_ints(ny, rng);
    const auto ref = expected(g, x, w, b.data(), nullptr, ConvActivation::Hardswish);
    const auto ref_res = expected(g, x, w, b.data(), res.data(), ConvActivation::Hardswish);
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      for (ConvAlgorithm algo : {ConvAlgorithm::Auto, ConvAlgorithm::Reference, ConvAlgorithm::Pointwise,
                                 ConvAlgorithm::Im2colGemm, ConvAlgorithm::Depthwise, ConvAlgorithm::Grouped,
                                 ConvAlgorithm::Winograd}) {
        if (!kernels::conv_algorithm_supports(algo, g)) continue;
        SCOPED_TRACE(g.to_string() + " isa " + kernels::isa_name(isa) + " algo " + kernels::conv_algorithm_name(algo));
        std::vector<float> y(static_cast<size_t>(ny), NAN);
        kernels::conv2d_forward(g, x.data(), w.data(), b.data(), y.data(), algo, ConvActivation::Hardswish);
        ASSERT_EQ(y, ref);
      }
      SCOPED_TRACE(g.to_string() + " packed, isa " + kernels::isa_name(isa));
      const kernels::PackedConvWeights packed = kernels::pack_conv_weights(g, w.data());
      std::vector<float> y(static_cast<size_t>(ny), NAN);
      kernels::conv2d_forward_packed(g, x.data(), packed, w.data(), b.data(), y.data(), ConvActivation::Hardswish);
      EXPECT_EQ(y, ref);
      kernels::conv2d_forward_packed(g, x.data(), packed, w.data(), b.data(), y.data(), ConvActivation::Hardswish,
                                     res.data());
      EXPECT_EQ(y, ref_res);
    }
  }
}

// Non-finite outputs: Hardswish keeps NaN, maps +inf to +inf (inf * 6 / 6) and -inf to NaN (-inf * 0), as the
// element-wise op does; the fused kernel agrees with it element for element.
TEST(ConvActivations, FusedHardswishMatchesTheOpOnNonFiniteValues) {
  std::vector<float> x(21);
  const float specials[] = {NAN, INFINITY, -INFINITY, -3.0f, 3.0f, -0.0f, 0.0f, 1e30f, -1e30f, 2.5f, -2.5f};
  for (size_t i = 0; i < x.size(); ++i) x[i] = specials[i % 11];
  const std::vector<float> w = {1.0f};
  for (kernels::Isa isa : kernels::supported_isas()) {
    kernels::ScopedIsa scoped(isa);
    std::vector<float> y(21);
    kernels::pointwise_direct_forward({.batch = 1, .in_channels = 1, .out_channels = 1, .pixels = 21, .x = x.data(),
                                       .w = w.data(), .y = y.data(), .activation = ConvActivation::Hardswish});
    for (size_t i = 0; i < x.size(); ++i) {
      const float want = kernels::unary_reference(kernels::Unary::Hardswish, x[i]);
      SCOPED_TRACE("x = " + std::to_string(x[i]) + " isa " + kernels::isa_name(isa));
      if (std::isnan(want)) {
        EXPECT_TRUE(std::isnan(y[i]));
      } else {
        EXPECT_EQ(y[i], want);
      }
    }
  }
}

}  // namespace
}  // namespace omniloc
