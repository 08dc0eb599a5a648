// The space-to-depth rewrite of strided convolutions (engine/kernels/conv2d_space_to_depth.h). The rewrite itself
// is exact: the 3x3 layer on the rearranged input and weights, run by the plain reference, EQUALS the original
// layer's reference on small integers (every sum exact in float), for AlexNet's stem and other kernels, strides,
// paddings and odd maps. The packed inference path (the 3x3 layer on Winograd: F(4x4) in FP32, whose transforms
// round, and F(2x2) in BF16 packing, exact on small integers) against the reference: FP32 within 1e-5 of each
// output's sum of term magnitudes (the F(4x4) tests' bound), BF16 exactly, every ISA, 1 and 2 threads, with bias,
// residual and ReLU; on random floats within 16x the im2col GEMM's error. And which layers get it.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_reference.h"
#include "engine/kernels/conv2d_space_to_depth.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/random.h"
#include "engine/threading.h"
#include "conv_test_util.h"

namespace omniloc {
namespace {

using kernels::ConvGeometry;

ConvGeometry strided(int64_t n, int64_t cin, int64_t h, int64_t w, int64_t cout, int64_t k, int64_t s, int64_t pad) {
  ConvGeometry g;
  g.batch = n, g.in_channels = cin, g.in_h = h, g.in_w = w, g.out_channels = cout;
  g.kernel_h = g.kernel_w = k;
  g.stride_h = g.stride_w = s;
  g.pad_h = g.pad_w = pad;
  return g;
}

// AlexNet's stem at a reduced map (and at the paper's 128 x 512), then every kernel of 2s+1 .. 3s taps for
// strides 2-4, paddings 0 to past the kernel's reach on one side, odd maps, batch 2, channel counts off the tiles.
std::vector<ConvGeometry> cases() {
  return {strided(1, 3, 35, 70, 64, 11, 4, 2),  strided(1, 3, 128, 512, 64, 11, 4, 2),
          strided(2, 3, 19, 27, 17, 12, 4, 0),  strided(1, 4, 17, 23, 16, 5, 2, 2),
          strided(1, 5, 16, 21, 20, 6, 2, 1),   strided(2, 2, 22, 25, 18, 7, 3, 3),
          strided(1, 2, 20, 31, 33, 9, 3, 4),   strided(1, 3, 23, 29, 24, 10, 4, 5)};
}

using test::input_size;
using test::output_size;
using test::small_ints;
using test::weight_size;

TEST(SpaceToDepth, TheRewrittenLayerEqualsTheOriginalExactlyOnSmallIntegers) {
  Rng rng(41);
  for (const ConvGeometry& g : cases()) {
    ASSERT_TRUE(kernels::space_to_depth_supports(g)) << g.to_string();
    const ConvGeometry g2 = kernels::space_to_depth_geometry(g);
    ASSERT_EQ(g2.out_h(), g.out_h()) << g.to_string();
    ASSERT_EQ(g2.out_w(), g.out_w()) << g.to_string();
    EXPECT_EQ(g2.kernel_h, 3);
    EXPECT_EQ(g2.in_channels, g.in_channels * g.stride_h * g.stride_w);
    const auto x = small_ints(input_size(g), rng), w = small_ints(weight_size(g), rng);
    const auto b = small_ints(g.out_channels, rng);
    std::vector<float> want(static_cast<size_t>(output_size(g))), got(want.size(), NAN);
    kernels::conv2d_forward_reference<float>(g, x.data(), w.data(), b.data(), want.data());
    const std::vector<float> w2 = kernels::space_to_depth_weights(g, w.data());
    ASSERT_EQ(static_cast<int64_t>(w2.size()), weight_size(g2));
    for (int threads : {1, 2}) {
      ScopedNumThreads nt(threads);
      std::vector<float> x2(static_cast<size_t>(input_size(g2)), NAN);
      kernels::space_to_depth_input(g, x.data(), x2.data());
      kernels::conv2d_forward_reference<float>(g2, x2.data(), w2.data(), b.data(), got.data());
      EXPECT_EQ(got, want) << g.to_string() << " threads " << threads;
    }
  }
}

TEST(SpaceToDepth, PackedPathWithinTheWinogradBoundFp32AndExactInBf16) {
  Rng rng(42);
  double worst = 0;
  for (const ConvGeometry& g : cases()) {
    const int64_t ny = output_size(g);
    const test::SmallIntLayer layer = test::small_int_layer(g, rng);
    const std::vector<float>&x = layer.x, &w = layer.w, &b = layer.b, &residual = layer.residual;
    const std::vector<double>&ref = layer.reference.y, &mag = layer.reference.magnitude;
    for (const kernels::Precision precision : {kernels::Precision::Fp32, kernels::Precision::Bf16}) {
      kernels::ScopedPackingPrecision scoped_precision(precision);
      const kernels::PackedConvWeights packed = kernels::pack_conv_weights(g, w.data());
      ASSERT_NE(packed.space_to_depth, nullptr) << g.to_string();
      EXPECT_EQ(packed.space_to_depth->algorithm, kernels::ConvAlgorithm::Winograd);
      EXPECT_TRUE(packed.holds_weights());
      for (kernels::Isa isa : kernels::supported_isas()) {
        kernels::ScopedIsa scoped(isa);
        for (int threads : {1, 2}) {
          ScopedNumThreads nt(threads);
          std::vector<float> y(ny, NAN);
          kernels::conv2d_forward_packed(g, x.data(), packed, nullptr, b.data(), y.data(),
                                         kernels::ConvActivation::Relu, residual.data());
          double case_worst = 0;
          for (int64_t i = 0; i < ny; ++i) case_worst = std::max(case_worst, std::abs(y[i] - ref[i]) / mag[i]);
          const std::string where = g.to_string() + " isa " + kernels::isa_name(isa) + " threads " +
                                    std::to_string(threads) + (precision == kernels::Precision::Bf16 ? " bf16" : "");
          if (precision == kernels::Precision::Bf16) {
            EXPECT_EQ(case_worst, 0.0) << where;
          } else {
            EXPECT_LE(case_worst, 1e-5) << where;
            worst = std::max(worst, case_worst);
          }
        }
      }
    }
  }
  std::printf("  FP32 packed path: largest |error| / sum of |terms| %.3g\n", worst);
}

TEST(SpaceToDepth, RandomFloatsWithinAFewTimesTheGemmError) {
  Rng rng(43);
  for (const ConvGeometry& g : {strided(1, 3, 128, 512, 64, 11, 4, 2), strided(2, 4, 33, 47, 32, 5, 2, 2)}) {
    std::vector<float> x(static_cast<size_t>(input_size(g))), w(static_cast<size_t>(weight_size(g)));
    std::vector<float> b(static_cast<size_t>(g.out_channels));
    for (auto& v : x) v = static_cast<float>(rng.uniform(0.0, 1.0));  // an image's [0, 1]
    const double bound = 1.0 / std::sqrt(static_cast<double>(g.kernel_area() * g.in_channels));
    for (auto& v : w) v = static_cast<float>(rng.uniform(-bound, bound));
    for (auto& v : b) v = static_cast<float>(rng.uniform(-0.1, 0.1));
    std::vector<double> xd(x.begin(), x.end()), wd(w.begin(), w.end()), bd(b.begin(), b.end());
    std::vector<double> ref(static_cast<size_t>(output_size(g)));
    kernels::conv2d_forward_reference<double>(g, xd.data(), wd.data(), bd.data(), ref.data());
    double scale = 0;
    for (double v : ref) scale = std::max(scale, std::abs(v));
    auto max_error = [&](const std::vector<float>& y) {
      double e = 0;
      for (size_t i = 0; i < y.size(); ++i) e = std::max(e, std::abs(y[i] - ref[i]));
      return e;
    };
    std::vector<float> y_s2d(ref.size()), y_gemm(ref.size());
    kernels::conv2d_forward_packed(g, x.data(), kernels::pack_conv_weights(g, w.data()), nullptr, b.data(),
                                   y_s2d.data());
    kernels::conv2d_forward(g, x.data(), w.data(), b.data(), y_gemm.data(), kernels::ConvAlgorithm::Im2colGemm);
    const double s2d = max_error(y_s2d), gemm = max_error(y_gemm);
    std::printf("  %s: max |error| space-to-depth %.3g, im2col gemm %.3g (ratio %.2f), max |y| %.3g\n",
                g.to_string().c_str(), s2d, gemm, s2d / gemm, scale);
    EXPECT_GT(scale, 0.3);
    EXPECT_LE(s2d, 16.0 * gemm) << g.to_string();
    EXPECT_LE(s2d, 2.5e-5 * scale) << g.to_string();
  }
}

TEST(SpaceToDepth, ChosenOnlyWhereItAppliesAndWhenSwitchedOn) {
  const ConvGeometry stem = strided(1, 3, 11, 11, 64, 11, 4, 2);
  const std::vector<float> w(static_cast<size_t>(weight_size(stem)), 0.5f);
  EXPECT_NE(kernels::pack_conv_weights(stem, w.data()).space_to_depth, nullptr);
  {
    const bool was = kernels::conv_space_to_depth_enabled();
    kernels::set_conv_space_to_depth(false);
    const kernels::PackedConvWeights p = kernels::pack_conv_weights(stem, w.data());
    EXPECT_EQ(p.space_to_depth, nullptr);
    EXPECT_EQ(p.algorithm, kernels::ConvAlgorithm::Im2colGemm);
    kernels::set_conv_space_to_depth(was);
  }
  {
    const bool was = kernels::conv_winograd_enabled();
    kernels::set_conv_winograd(false);  // --winograd off: the im2col GEMM, nothing rewritten
    EXPECT_EQ(kernels::pack_conv_weights(stem, w.data()).space_to_depth, nullptr);
    kernels::set_conv_winograd(was);
  }
  ConvGeometry other = stem;
  other.stride_h = other.stride_w = 2;  // 6 strides wide
  EXPECT_FALSE(kernels::space_to_depth_supports(other));
  other = stem;
  other.stride_w = 2;  // unequal strides
  EXPECT_FALSE(kernels::space_to_depth_supports(other));
  other = strided(1, 1, 11, 11, 64, 5, 2, 2);  // 4 channels after the rearrangement
  EXPECT_FALSE(kernels::space_to_depth_supports(other));
  other = strided(1, 4, 11, 11, 8, 5, 2, 2);  // 8 out
  EXPECT_FALSE(kernels::space_to_depth_supports(other));
  other = strided(1, 6, 11, 11, 64, 5, 2, 2);
  other.groups = 2;
  EXPECT_FALSE(kernels::space_to_depth_supports(other));
  other = strided(1, 3, 11, 11, 64, 3, 1, 1);  // stride 1
  EXPECT_FALSE(kernels::space_to_depth_supports(other));
  other = strided(1, 3, 11, 11, 64, 4, 2, 1);  // 2 strides wide
  EXPECT_FALSE(kernels::space_to_depth_supports(other));
  other = strided(1, 3, 11, 11, 64, 5, 2, 2);
  other.dilation_h = other.dilation_w = 2;
  EXPECT_FALSE(kernels::space_to_depth_supports(other));
}

}  // namespace
}  // namespace omniloc
