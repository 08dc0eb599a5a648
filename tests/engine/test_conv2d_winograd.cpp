// Winograd F(2x2, 3x3) (engine/kernels/conv2d_winograd.h) against the scalar reference: exactly on small
// integers (every intermediate is a multiple of 1/4, see the header) for every ISA, 1 and 2 threads and both
// threading schemes, and within a measured bound on random floats; plus which layers pack_conv_weights gives it.
// F(4x4, 3x3), whose transforms are not exact, within bounds on small integers and on random floats. The lean
// path (WinogradSource: U made at each forward) against the packed one and the same bounds.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_reference.h"
#include "engine/kernels/conv2d_winograd.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/random.h"
#include "engine/threading.h"
#include "conv_test_util.h"

namespace omniloc {
namespace {

using kernels::ConvAlgorithm;
using kernels::ConvGeometry;

ConvGeometry geom3x3(int64_t n, int64_t cin, int64_t h, int64_t w, int64_t cout, int64_t pad) {
  ConvGeometry g;
  g.batch = n, g.in_channels = cin, g.in_h = h, g.in_w = w, g.out_channels = cout;
  g.kernel_h = g.kernel_w = 3;
  g.pad_h = g.pad_w = pad;
  return g;
}

using test::input_size;
using test::output_size;
using test::small_ints;
using test::weight_size;

// A layer of random floats whose outputs are O(1) (x in [-1, 1], w scaled by 1 / sqrt(9 Cin), b in +-0.1), its
// output in double by the reference, and the largest |output|.
struct RandomLayer {
  std::vector<float> x, w, b;
  std::vector<double> y;
  double scale = 0;
  double max_error(const std::vector<float>& out) const {
    double e = 0;
    for (size_t i = 0; i < y.size(); ++i) e = std::max(e, std::abs(out[i] - y[i]));
    return e;
  }
};
RandomLayer random_layer(const ConvGeometry& g, Rng& rng) {
  RandomLayer r;
  r.x.resize(static_cast<size_t>(input_size(g)));
  r.w.resize(static_cast<size_t>(weight_size(g)));
  r.b.resize(static_cast<size_t>(g.out_channels));
  for (auto& v : r.x) v = static_cast<float>(rng.uniform(-1.0, 1.0));
  const double bound = 1.0 / std::sqrt(static_cast<double>(g.kernel_area() * g.in_channels));
  for (auto& v : r.w) v = static_cast<float>(rng.uniform(-bound, bound));
  for (auto& v : r.b) v = static_cast<float>(rng.uniform(-0.1, 0.1));
  std::vector<double> xd(r.x.begin(), r.x.end()), wd(r.w.begin(), r.w.end()), bd(r.b.begin(), r.b.end());
  r.y.resize(static_cast<size_t>(output_size(g)));
  kernels::conv2d_forward_reference<double>(g, xd.data(), wd.data(), bd.data(), r.y.data());
  for (double v : r.y) r.scale = std::max(r.scale, std::abs(v));
  return r;
}

// Shapes for every leftover: odd output sizes (half-used tiles), padding 0, 1 and 2, a 1x1 output, batch 2,
// channel counts off the GEMM tile; and for both threading schemes: many blocks per image (each thread its
// own blocks: 17 -> 18 channels at 64x150 is 6 blocks of 6 tile rows) and few (all threads on one block: 64 ->
// 48 at 6x40 is one block; 128 -> 128 at 10x64 is three, the last a single tile row); and two or three blocks
// on two threads, where each thread takes a share of the output channels (150 -> 151 at 8x32 and 12x32:
// output channels not a multiple of the 14-row panels; batch 2 of 33 -> 17 at 3x3 is two one-block images).
std::vector<ConvGeometry> winograd_cases() {
  return {geom3x3(1, 16, 5, 7, 16, 1),    geom3x3(2, 19, 9, 33, 21, 0),  geom3x3(1, 24, 11, 17, 40, 2),
          geom3x3(1, 16, 1, 1, 20, 1),    geom3x3(1, 3, 4, 6, 5, 1),     geom3x3(1, 17, 64, 150, 18, 1),
          geom3x3(1, 64, 6, 40, 48, 1),   geom3x3(1, 128, 10, 64, 128, 1), geom3x3(2, 33, 3, 3, 17, 0),
          geom3x3(1, 150, 8, 32, 151, 1), geom3x3(1, 150, 12, 32, 151, 1)};
}

TEST(Winograd, EqualsTheReferenceExactlyOnSmallIntegers) {
  Rng rng(21);
  for (const ConvGeometry& g : winograd_cases()) {
    ASSERT_TRUE(kernels::winograd_supports(g)) << g.to_string();
    const int64_t ny = output_size(g);
    const auto x = small_ints(input_size(g), rng), w = small_ints(weight_size(g), rng);
    const auto b = small_ints(g.out_channels, rng), residual = small_ints(ny, rng);
    std::vector<float> y_ref(ny), relu_ref(ny), residual_ref(ny);
    kernels::conv2d_forward_reference<float>(g, x.data(), w.data(), b.data(), y_ref.data());
    for (int64_t i = 0; i < ny; ++i) {
      relu_ref[i] = std::max(0.0f, y_ref[i]);
      residual_ref[i] = std::max(0.0f, y_ref[i] + residual[i]);
    }
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      const std::vector<kernels::PackedA> u = kernels::winograd_pack_weights(g, w.data());
      for (int threads : {1, 2}) {
        ScopedNumThreads scoped_threads(threads);
        SCOPED_TRACE(g.to_string() + " isa " + kernels::isa_name(isa) + " threads " + std::to_string(threads));
        std::vector<float> y(ny, NAN);
        kernels::conv2d_forward(g, x.data(), w.data(), b.data(), y.data(), ConvAlgorithm::Winograd);
        EXPECT_EQ(y, y_ref);
        std::fill(y.begin(), y.end(), NAN);
        kernels::winograd_forward(g, x.data(), u, b.data(), y.data(), true, nullptr);
        EXPECT_EQ(y, relu_ref);
        std::fill(y.begin(), y.end(), NAN);
        kernels::winograd_forward(g, x.data(), u, b.data(), y.data(), true, residual.data());
        EXPECT_EQ(y, residual_ref);
      }
    }
  }
}

// The inference path: pack_conv_weights picks Winograd for 3x3 stride-1 layers with >= 16 channels in and
// out (FP32 packing, not switched off), and conv2d_forward_packed runs it, epilogue included.
TEST(Winograd, PackedInferencePathChoosesItAndEqualsTheReference) {
  // Exactness is F(2x2, 3x3)'s: F(4x4), which the packing would take for up to 128 input channels, has its own
  // bounded-error tests below.
  const kernels::ScopedWinogradF4 f2_only(false);
  Rng rng(22);
  for (const ConvGeometry& g : winograd_cases()) {
    const bool expected = g.in_channels >= 16 && g.out_channels >= 16;
    const int64_t ny = output_size(g);
    const auto x = small_ints(input_size(g), rng), w = small_ints(weight_size(g), rng);
    const auto b = small_ints(g.out_channels, rng), residual = small_ints(ny, rng);
    std::vector<float> residual_ref(ny);
    kernels::conv2d_forward_reference<float>(g, x.data(), w.data(), b.data(), residual_ref.data());
    for (int64_t i = 0; i < ny; ++i) residual_ref[i] = std::max(0.0f, residual_ref[i] + residual[i]);
    const kernels::PackedConvWeights packed = kernels::pack_conv_weights(g, w.data());
    EXPECT_EQ(packed.algorithm == ConvAlgorithm::Winograd, expected) << g.to_string();
    EXPECT_TRUE(packed.holds_weights());
    for (int threads : {1, 2}) {
      ScopedNumThreads scoped_threads(threads);
      std::vector<float> y(ny, NAN);
      // No plain weights: the packed ones must be all the forward needs.
      kernels::conv2d_forward_packed(g, x.data(), packed, nullptr, b.data(), y.data(),
                                     kernels::ConvActivation::Relu, residual.data());
      EXPECT_EQ(y, residual_ref) << g.to_string() << " threads " << threads;
    }
  }
}

// BF16 (engine/kernels/gemm_bf16.h): U is rounded to bfloat16 at packing and V as the GEMM packs it. On
// small integers both are exact in bfloat16 (|U| <= 27 in steps of 1/4 and |V| <= 48: at most 7 significant
// bits), so the result still equals the reference exactly.
TEST(Winograd, Bf16PackingEqualsTheReferenceExactlyOnSmallIntegers) {
  Rng rng(25);
  for (const ConvGeometry& g : {geom3x3(1, 32, 9, 33, 40, 1), geom3x3(1, 128, 10, 64, 128, 1)}) {
    const int64_t ny = output_size(g);
    const auto x = small_ints(input_size(g), rng), w = small_ints(weight_size(g), rng);
    const auto b = small_ints(g.out_channels, rng);
    std::vector<float> y_ref(ny);
    kernels::conv2d_forward_reference<float>(g, x.data(), w.data(), b.data(), y_ref.data());
    kernels::ScopedPackingPrecision bf16(kernels::Precision::Bf16);
    const kernels::PackedConvWeights packed = kernels::pack_conv_weights(g, w.data());
    ASSERT_EQ(packed.algorithm, ConvAlgorithm::Winograd);
    ASSERT_EQ(packed.winograd[0].precision(), kernels::Precision::Bf16);
    for (int threads : {1, 2}) {
      ScopedNumThreads scoped_threads(threads);
      std::vector<float> y(ny, NAN);
      kernels::conv2d_forward_packed(g, x.data(), packed, nullptr, b.data(), y.data());
      EXPECT_EQ(y, y_ref) << g.to_string() << " threads " << threads;
    }
  }
}

// The BF16 driver (conv2d_winograd_bf16.cpp) computes each tile's sums as the sgemm_packed_a path does (one K
// block, the same micro-kernel and store), so on random floats the two must give the same bits: every ISA
// (VDPBF16PS and the plain tile), 1 and 2 threads, both threading schemes (the winograd_cases), ReLU and residual,
// SiLU and Hardswish.
TEST(Winograd, Bf16DriverGivesTheGemmPathsBitsOnRandomFloats) {
  Rng rng(26);
  std::vector<ConvGeometry> cases = winograd_cases();
  cases.push_back(geom3x3(1, 64, 32, 128, 256, 1));  // EfficientNetV2-L's features.2 fused-MBConv 3x3
  cases.push_back(geom3x3(1, 20, 12, 40, 24, 1));    // rows a multiple of 8 wide, one block (threads share it)
  for (const ConvGeometry& g : cases) {
    const int64_t ny = output_size(g);
    std::vector<float> x(input_size(g)), w(weight_size(g)), b(g.out_channels), residual(ny);
    for (auto* v : {&x, &w, &b, &residual})
      for (float& f : *v) f = static_cast<float>(rng.uniform(-1.0, 1.0));
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      const std::vector<kernels::PackedA> u = kernels::winograd_pack_weights(g, w.data(), kernels::Precision::Bf16);
      ASSERT_TRUE(kernels::winograd_bf16_direct_supports(u));
      for (int threads : {1, 2}) {
        ScopedNumThreads scoped_threads(threads);
        SCOPED_TRACE(g.to_string() + " isa " + kernels::isa_name(isa) + " threads " + std::to_string(threads));
        for (const float* res : std::vector<const float*>{nullptr, residual.data()}) {
          std::vector<float> direct(ny, NAN), gemm(ny, NAN);
          kernels::winograd_forward(g, x.data(), u, b.data(), direct.data(), res != nullptr, res);
          kernels::set_winograd_bf16_direct(false);
          kernels::winograd_forward(g, x.data(), u, b.data(), gemm.data(), res != nullptr, res);
          kernels::set_winograd_bf16_direct(true);
          ASSERT_EQ(0, std::memcmp(direct.data(), gemm.data(), sizeof(float) * ny));
        }
        // SiLU and Hardswish: the driver runs them per channel and block, the GEMM path in one pass; the element-
        // wise kernel's vector lanes and its scalar tail differ, so the bits agree where no call has a tail (each
        // block's rows a multiple of 16 floats). test_silu_fused.cpp bounds the rest.
        if (g.out_w() % 8 != 0) continue;
        for (kernels::ConvActivation act : {kernels::ConvActivation::Silu, kernels::ConvActivation::Hardswish}) {
          std::vector<float> direct(ny, NAN), gemm(ny, NAN);
          kernels::winograd_forward(g, x.data(), u, b.data(), direct.data(), act, nullptr);
          kernels::set_winograd_bf16_direct(false);
          kernels::winograd_forward(g, x.data(), u, b.data(), gemm.data(), act, nullptr);
          kernels::set_winograd_bf16_direct(true);
          ASSERT_EQ(0, std::memcmp(direct.data(), gemm.data(), sizeof(float) * ny))
              << kernels::conv_activation_name(act);
        }
      }
    }
  }
}

TEST(Winograd, NotChosenWhenSwitchedOffOrForOtherShapes) {
  Rng rng(23);
  const ConvGeometry g = geom3x3(1, 32, 8, 8, 32, 1);
  const auto w = small_ints(weight_size(g), rng);
  EXPECT_EQ(kernels::pack_conv_weights(g, w.data()).algorithm, ConvAlgorithm::Winograd);
  kernels::set_conv_winograd(false);
  EXPECT_EQ(kernels::pack_conv_weights(g, w.data()).algorithm, ConvAlgorithm::Im2colGemm);
  kernels::set_conv_winograd(true);
  ConvGeometry thin = g;  // too few channels for the 16 GEMMs: im2col's K = 9 Cin does better
  thin.in_channels = 8;
  EXPECT_TRUE(kernels::winograd_supports(thin));
  EXPECT_EQ(kernels::pack_conv_weights(thin, w.data()).algorithm, ConvAlgorithm::Im2colGemm);
  ConvGeometry strided = g;
  strided.stride_h = strided.stride_w = 2;
  EXPECT_FALSE(kernels::winograd_supports(strided));
  EXPECT_EQ(kernels::pack_conv_weights(strided, w.data()).algorithm, ConvAlgorithm::Im2colGemm);
  ConvGeometry dilated = g;
  dilated.dilation_h = dilated.dilation_w = 2;
  dilated.pad_h = dilated.pad_w = 2;
  EXPECT_FALSE(kernels::winograd_supports(dilated));
  ConvGeometry grouped = g;
  grouped.groups = 2;
  EXPECT_FALSE(kernels::winograd_supports(grouped));
  EXPECT_THROW(kernels::winograd_pack_weights(strided, w.data()), std::invalid_argument);
  EXPECT_THROW(kernels::conv2d_forward(strided, w.data(), w.data(), nullptr, nullptr, ConvAlgorithm::Winograd),
               std::invalid_argument);
}

// Random floats: the transforms round differently from the direct sum. Against the reference in double, the
// largest error relative to the largest |output| must stay within 4x the im2col GEMM's on the same data (the
// F(2x2, 3x3) transforms add at most 4 terms at a time, so a few times the direct error is what theory allows;
// measured: see the trace) and below 2e-6 absolute on these O(1) outputs.
TEST(Winograd, RandomFloatsWithinAFewTimesTheGemmError) {
  Rng rng(24);
  for (const ConvGeometry& g : {geom3x3(1, 64, 16, 64, 64, 1), geom3x3(1, 256, 8, 32, 256, 1)}) {
    const RandomLayer r = random_layer(g, rng);
    const std::vector<float>& x = r.x;
    const std::vector<float>& w = r.w;
    const std::vector<float>& b = r.b;
    const double scale = r.scale;
    auto max_error = [&](ConvAlgorithm algo) {
      std::vector<float> y(output_size(g));
      kernels::conv2d_forward(g, x.data(), w.data(), b.data(), y.data(), algo);
      return r.max_error(y);
    };
    const double winograd = max_error(ConvAlgorithm::Winograd), gemm = max_error(ConvAlgorithm::Im2colGemm);
    SCOPED_TRACE(g.to_string() + ": max |error| winograd " + std::to_string(winograd) + ", im2col gemm " +
                 std::to_string(gemm) + ", max |y| " + std::to_string(scale));
    std::printf("  %s: max |error| winograd %.3g, im2col gemm %.3g (ratio %.2f), max |y| %.3g\n",
                g.to_string().c_str(), winograd, gemm, winograd / gemm, scale);
    EXPECT_GT(scale, 0.5);
    EXPECT_LE(winograd, 4.0 * gemm);
    EXPECT_LE(winograd, 2e-6 * scale);
  }
}

// F(4x4, 3x3) on every shape above (every leftover of its 4x4 tiles: outputs of 1 to 150 columns, padding 0-2,
// both threading schemes), every ISA, 1 and 2 threads, with bias, residual and ReLU, on small integers. Not
// exact (G's 1/6, 1/12, 1/24 round, and B^T / A^T scale by up to 5 and 8), so each output must be within
// 1e-5 of the sum of its terms' magnitudes (sum |x| |w| + |b| + |residual|) of the reference: float32 rounding
// through transforms that amplify by ~10^2-10^3 is ~1e-5 of that sum at worst, and the largest ratio seen here
// is printed (measured: ~1e-7); a wrong tap or tile would miss by whole terms.
// The largest |error| / sum of |terms| of the packed variant (tile, the geometries' kernel) over `cases`, every
// ISA, 1 and 2 threads, with bias, residual and ReLU, on small integers; each case must stay within `bound`.
double inexact_winograd_worst(const std::vector<ConvGeometry>& cases, int tile, double bound, Rng& rng) {
  double worst = 0;
  for (const ConvGeometry& g : cases) {
    const int64_t ny = output_size(g);
    const test::SmallIntLayer layer = test::small_int_layer(g, rng);
    const std::vector<float>&x = layer.x, &w = layer.w, &b = layer.b, &residual = layer.residual;
    const std::vector<double>&ref = layer.reference.y, &mag = layer.reference.magnitude;
    const std::vector<kernels::PackedA> u =
        kernels::winograd_pack_weights(g, w.data(), kernels::Precision::Fp32, tile);
    EXPECT_EQ(u.size(), 36u);
    EXPECT_EQ(kernels::winograd_tile(g, u), tile);
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      for (int threads : {1, 2}) {
        ScopedNumThreads scoped_threads(threads);
        std::vector<float> y(ny, NAN);
        kernels::winograd_forward(g, x.data(), u, b.data(), y.data(), true, residual.data());
        double case_worst = 0;
        for (int64_t i = 0; i < ny; ++i) case_worst = std::max(case_worst, std::abs(y[i] - ref[i]) / mag[i]);
        EXPECT_LE(case_worst, bound) << g.to_string() << " isa " << kernels::isa_name(isa) << " threads " << threads;
        worst = std::max(worst, case_worst);
        // The lean path (U made at each forward, in float where the packing rounds a double U once): the same bound.
        const kernels::WinogradSource source = kernels::winograd_prepare_source(g, w.data(), tile);
        std::vector<float> lean(ny, NAN);
        kernels::winograd_forward(g, x.data(), source, b.data(), lean.data(), kernels::ConvActivation::Relu,
                                  residual.data());
        double lean_worst = 0;
        for (int64_t i = 0; i < ny; ++i) lean_worst = std::max(lean_worst, std::abs(lean[i] - ref[i]) / mag[i]);
        EXPECT_LE(lean_worst, bound) << "lean " << g.to_string() << " isa " << kernels::isa_name(isa) << " threads "
                                     << threads;
        worst = std::max(worst, lean_worst);
      }
    }
  }
  return worst;
}

// F(4x4, 3x3) on every shape above (every leftover of its 4x4 tiles: outputs of 1 to 150 columns, padding 0-2,
// both threading schemes), every ISA, 1 and 2 threads, with bias, residual and ReLU, on small integers. Not
// exact (G's 1/6, 1/12, 1/24 round, and B^T / A^T scale by up to 5 and 8), so each output must be within
// 1e-5 of the sum of its terms' magnitudes (sum |x| |w| + |b| + |residual|) of the reference: float32 rounding
// through transforms that amplify by ~10^2-10^3 is ~1e-5 of that sum at worst, and the largest ratio seen here
// is printed (measured: ~1.6e-6); a wrong tap or tile would miss by whole terms.
TEST(Winograd, F4WithinItsRoundingOfTheReferenceOnSmallIntegers) {
  Rng rng(25);
  const double worst = inexact_winograd_worst(winograd_cases(), 4, 1e-5, rng);
  std::printf("  F(4x4, 3x3) on small integers: largest |error| / sum of |terms| %.3g\n", worst);
}

ConvGeometry geom5x5(int64_t n, int64_t cin, int64_t h, int64_t w, int64_t cout, int64_t pad) {
  ConvGeometry g = geom3x3(n, cin, h, w, cout, pad);
  g.kernel_h = g.kernel_w = 5;
  return g;
}

// F(2x2, 5x5), the same bound and the same kinds of shapes: AlexNet's features.3 (64 -> 192 on 15x63, padding 2),
// padding 0 to 4, odd and one-pixel outputs, batch 2, many blocks per image, one block, and the output-channel
// split of two or three blocks on two threads.
TEST(Winograd, F25WithinItsRoundingOfTheReferenceOnSmallIntegers) {
  Rng rng(28);
  const std::vector<ConvGeometry> cases = {
      geom5x5(1, 64, 15, 63, 192, 2), geom5x5(2, 19, 9, 33, 21, 0),  geom5x5(1, 24, 11, 17, 40, 4),
      geom5x5(1, 16, 1, 1, 20, 2),    geom5x5(1, 17, 64, 150, 18, 2), geom5x5(1, 64, 6, 40, 48, 2),
      geom5x5(2, 33, 5, 5, 17, 2),    geom5x5(1, 150, 8, 32, 151, 2), geom5x5(1, 16, 7, 9, 16, 1)};
  for (const ConvGeometry& g : cases) ASSERT_TRUE(kernels::winograd5_supports(g)) << g.to_string();
  const double worst = inexact_winograd_worst(cases, 2, 1e-5, rng);
  std::printf("  F(2x2, 5x5) on small integers: largest |error| / sum of |terms| %.3g\n", worst);
}

// Random floats, as the F(2x2) test above: F(4x4)'s error against the reference in double, relative to the
// largest |output|, within 16x the im2col GEMM's on the same data and below 2.5e-5 on EfficientNetV2-L's and
// ResNet-152's large-map 3x3 shapes. F(4x4) rounds more than F(2x2): measured 3.5-8.8e-6 of the largest output
// here, 6-10x the GEMM's error (the printout), where F(2x2) is below the GEMM's.
TEST(Winograd, F4RandomFloatsWithinItsBound) {
  Rng rng(26);
  for (const ConvGeometry& g : {geom3x3(1, 64, 32, 128, 64, 1), geom3x3(1, 96, 16, 64, 128, 1),
                                geom3x3(2, 32, 18, 30, 24, 1)}) {
    const RandomLayer r = random_layer(g, rng);
    const double scale = r.scale;
    std::vector<float> y4(output_size(g)), yg(output_size(g));
    kernels::winograd_forward(g, r.x.data(), kernels::winograd_pack_weights(g, r.w.data(), kernels::Precision::Fp32, 4),
                              r.b.data(), y4.data(), false, nullptr);
    kernels::conv2d_forward(g, r.x.data(), r.w.data(), r.b.data(), yg.data(), ConvAlgorithm::Im2colGemm);
    const double f4 = r.max_error(y4), gemm = r.max_error(yg);
    std::printf("  %s: max |error| F(4x4) %.3g, im2col gemm %.3g (ratio %.2f), max |y| %.3g\n", g.to_string().c_str(),
                f4, gemm, f4 / gemm, scale);
    EXPECT_GT(scale, 0.5);
    EXPECT_LE(f4, 16.0 * gemm) << g.to_string();
    EXPECT_LE(f4, 2.5e-5 * scale) << g.to_string();
    std::vector<float> lean(output_size(g));
    kernels::winograd_forward(g, r.x.data(), kernels::winograd_prepare_source(g, r.w.data(), 4), r.b.data(), lean.data(),
                              kernels::ConvActivation::None, nullptr);
    const double f4_lean = r.max_error(lean);
    std::printf("    lean (U made at the forward, in float): max |error| %.3g\n", f4_lean);
    EXPECT_LE(f4_lean, 16.0 * gemm) << g.to_string();
    EXPECT_LE(f4_lean, 2.5e-5 * scale) << g.to_string();
  }
}

// F(2x2, 5x5) on AlexNet's features.3 shape with random floats, the same bounds as F(4x4) above.
TEST(Winograd, F25RandomFloatsWithinItsBound) {
  Rng rng(29);
  ConvGeometry g = geom3x3(1, 64, 15, 63, 192, 2);
  g.kernel_h = g.kernel_w = 5;
  const RandomLayer r = random_layer(g, rng);
  std::vector<float> y25(output_size(g)), yg(output_size(g));
  kernels::winograd_forward(g, r.x.data(), kernels::winograd_pack_weights(g, r.w.data()), r.b.data(), y25.data(), false,
                            nullptr);
  kernels::conv2d_forward(g, r.x.data(), r.w.data(), r.b.data(), yg.data(), ConvAlgorithm::Im2colGemm);
  const double f25 = r.max_error(y25), gemm = r.max_error(yg);
  std::printf("  %s: max |error| F(2x2, 5x5) %.3g, im2col gemm %.3g (ratio %.2f), max |y| %.3g\n",
              g.to_string().c_str(), f25, gemm, f25 / gemm, r.scale);
  EXPECT_GT(r.scale, 0.5);
  EXPECT_LE(f25, 16.0 * gemm);
  EXPECT_LE(f25, 2.5e-5 * r.scale);
}

// F(2x2, 5x5) is what the packing gives a 5x5 stride-1 layer with >= 16 channels in and out, unless switched
// off; in BF16 packing too, with U in FP32 (conv2d.cpp: BF16 U's error was 20x the BF16 GEMM's); strided 5x5s
// keep the im2col GEMM.
TEST(Winograd, F25ChosenForFiveByFiveLayers) {
  Rng rng(30);
  ConvGeometry g = geom3x3(1, 64, 15, 63, 192, 2);
  g.kernel_h = g.kernel_w = 5;
  const auto w = small_ints(weight_size(g), rng);
  {
    const kernels::PackedConvWeights p = kernels::pack_conv_weights(g, w.data());
    EXPECT_EQ(p.algorithm, kernels::winograd_5x5_enabled() ? ConvAlgorithm::Winograd : ConvAlgorithm::Im2colGemm);
  }
  kernels::set_winograd_5x5(false);
  EXPECT_EQ(kernels::pack_conv_weights(g, w.data()).algorithm, ConvAlgorithm::Im2colGemm);
  kernels::set_winograd_5x5(true);
  EXPECT_EQ(kernels::pack_conv_weights(g, w.data()).winograd.size(), 36u);
  {
    const kernels::ScopedPackingPrecision bf16(kernels::Precision::Bf16);
    const kernels::PackedConvWeights p = kernels::pack_conv_weights(g, w.data());
    EXPECT_EQ(p.algorithm, ConvAlgorithm::Winograd);
    ASSERT_EQ(p.winograd.size(), 36u);
    EXPECT_EQ(p.winograd[0].precision(), kernels::Precision::Fp32);
  }
  ConvGeometry strided = g;
  strided.stride_h = strided.stride_w = 2;
  EXPECT_FALSE(kernels::winograd5_supports(strided));
  EXPECT_EQ(kernels::pack_conv_weights(strided, w.data()).algorithm, ConvAlgorithm::Im2colGemm);
  EXPECT_THROW(kernels::winograd_pack_weights(g, w.data(), kernels::Precision::Fp32, 4), std::invalid_argument);
}

// Which tile the packing takes: F(4x4) for FP32 layers with up to 128 input channels while switched on,
// F(2x2) beyond, in BF16, and when switched off; bad tiles throw.
TEST(Winograd, F4ChosenForFewInputChannelsInFp32) {
  Rng rng(27);
  const ConvGeometry narrow = geom3x3(1, 64, 16, 64, 64, 1), wide = geom3x3(1, 256, 8, 32, 256, 1);
  const auto wn = small_ints(weight_size(narrow), rng), ww = small_ints(weight_size(wide), rng);
  EXPECT_EQ(kernels::pack_conv_weights(narrow, wn.data()).winograd.size(), kernels::winograd_f4_enabled() ? 36u : 16u);
  {
    const kernels::ScopedWinogradF4 on(true);
    EXPECT_EQ(kernels::pack_conv_weights(narrow, wn.data()).winograd.size(), 36u);
    EXPECT_EQ(kernels::pack_conv_weights(wide, ww.data()).winograd.size(), 16u);
    const kernels::ScopedPackingPrecision bf16(kernels::Precision::Bf16);
    EXPECT_EQ(kernels::pack_conv_weights(narrow, wn.data()).winograd.size(), 16u);
  }
  {
    const kernels::ScopedWinogradF4 off(false);
    EXPECT_EQ(kernels::pack_conv_weights(narrow, wn.data()).winograd.size(), 16u);
  }
  EXPECT_THROW(kernels::winograd_pack_weights(narrow, wn.data(), kernels::Precision::Fp32, 3), std::invalid_argument);
  EXPECT_THROW(kernels::winograd_pack_weights(narrow, wn.data(), kernels::Precision::Bf16, 4), std::invalid_argument);
}


// Memory-lean Winograd for a scope (conv2d.h set_conv_winograd_lean).
class ScopedLean {
 public:
  explicit ScopedLean(bool lean) : previous_(kernels::conv_winograd_lean()) { kernels::set_conv_winograd_lean(lean); }
  ~ScopedLean() { kernels::set_conv_winograd_lean(previous_); }
  ScopedLean(const ScopedLean&) = delete;
  ScopedLean& operator=(const ScopedLean&) = delete;

 private:
  bool previous_;
};

// F(2x2, 3x3) with U made at each forward from the plain kernels gives the packed path's bits on random floats:
// the weight transform does the packing's float operations in the same order and the GEMMs see the same panels,
// whichever chunk of output channels they come in. Every ISA, 1 and 2 threads, bias, residual + ReLU, SiLU and
// Hardswish; the shapes of winograd_cases() plus three whose U exceeds one chunk (kWinogradUChunkBytes): 512 ->
// 160 on a 4x8 map (one block, the threads share it), 300 -> 300 on 8x32 (two blocks) and on 5x10, batch 2.
TEST(Winograd, LeanGivesThePackedPathsBitsInF2) {
  Rng rng(31);
  std::vector<ConvGeometry> cases = winograd_cases();
  cases.push_back(geom3x3(1, 512, 4, 8, 160, 1));
  cases.push_back(geom3x3(1, 300, 8, 32, 300, 1));
  cases.push_back(geom3x3(2, 300, 5, 10, 300, 1));  // batch 2, an odd map, two chunks
  for (const ConvGeometry& g : cases) {
    const int64_t ny = output_size(g);
    std::vector<float> x(input_size(g)), w(weight_size(g)), b(g.out_channels), residual(ny);
    for (auto* v : {&x, &w, &b, &residual})
      for (float& f : *v) f = static_cast<float>(rng.uniform(-1.0, 1.0));
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      const std::vector<kernels::PackedA> u = kernels::winograd_pack_weights(g, w.data(), kernels::Precision::Fp32, 2);
      const kernels::WinogradSource source = kernels::winograd_prepare_source(g, w.data(), 2);
      ASSERT_EQ(source.positions(), 16);
      for (int threads : {1, 2}) {
        ScopedNumThreads scoped_threads(threads);
        SCOPED_TRACE(g.to_string() + " isa " + kernels::isa_name(isa) + " threads " + std::to_string(threads));
        for (kernels::ConvActivation act : {kernels::ConvActivation::None, kernels::ConvActivation::Relu,
                                            kernels::ConvActivation::Silu, kernels::ConvActivation::Hardswish}) {
          const float* res = act == kernels::ConvActivation::Relu ? residual.data() : nullptr;
          std::vector<float> lean(ny, NAN), packed(ny, NAN);
          kernels::winograd_forward(g, x.data(), source, b.data(), lean.data(), act, res);
          kernels::winograd_forward(g, x.data(), u, b.data(), packed.data(), act, res);
          ASSERT_EQ(0, std::memcmp(lean.data(), packed.data(), sizeof(float) * ny)) << kernels::conv_activation_name(act);
        }
      }
    }
  }
}

// What the packing keeps in lean mode: the plain kernels (WinogradSource) for FP32 Winograd layers, F(4x4) and
// F(2x2, 5x5) included, the im2col GEMM from kLeanGemmMinInChannels input channels, packed U in BF16; the
// forward on the lean packing with no plain weights equals the reference exactly on small integers (F(2x2)).
// A source that does not fit the layer is refused.
TEST(Winograd, LeanPackingKeepsThePlainKernels) {
  Rng rng(32);
  const ScopedLean lean(true);
  {
    const kernels::ScopedWinogradF4 f2_only(false);
    for (const ConvGeometry& g : winograd_cases()) {
      if (g.in_channels < 16 || g.out_channels < 16) continue;
      const int64_t ny = output_size(g);
      const auto x = small_ints(input_size(g), rng), w = small_ints(weight_size(g), rng);
      const auto b = small_ints(g.out_channels, rng), residual = small_ints(ny, rng);
      std::vector<float> ref(ny);
      kernels::conv2d_forward_reference<float>(g, x.data(), w.data(), b.data(), ref.data());
      for (int64_t i = 0; i < ny; ++i) ref[i] = std::max(0.0f, ref[i] + residual[i]);
      const kernels::PackedConvWeights packed = kernels::pack_conv_weights(g, w.data());
      ASSERT_EQ(packed.algorithm, ConvAlgorithm::Winograd) << g.to_string();
      EXPECT_TRUE(packed.winograd.empty());
      EXPECT_FALSE(packed.winograd_source.empty());
      EXPECT_TRUE(packed.holds_weights());
      for (int threads : {1, 2}) {
        ScopedNumThreads scoped_threads(threads);
        std::vector<float> y(ny, NAN);
        kernels::conv2d_forward_packed(g, x.data(), packed, nullptr, b.data(), y.data(), kernels::ConvActivation::Relu,
                                       residual.data());
        EXPECT_EQ(y, ref) << g.to_string() << " threads " << threads;
      }
    }
  }
  const ConvGeometry narrow = geom3x3(1, 64, 16, 64, 64, 1), deep = geom3x3(1, 512, 4, 16, 512, 1);
  ConvGeometry five = geom3x3(1, 64, 15, 63, 192, 2);
  five.kernel_h = five.kernel_w = 5;
  const auto wn = small_ints(weight_size(narrow), rng), wd = small_ints(weight_size(deep), rng);
  const auto w5 = small_ints(weight_size(five), rng);
  {
    const kernels::ScopedWinogradF4 on(true);
    EXPECT_EQ(kernels::pack_conv_weights(narrow, wn.data()).winograd_source.tile, 4);
  }
  EXPECT_EQ(kernels::pack_conv_weights(deep, wd.data()).algorithm, ConvAlgorithm::Im2colGemm);
  if (kernels::winograd_5x5_enabled()) {
    EXPECT_EQ(kernels::pack_conv_weights(five, w5.data()).winograd_source.kernel, 5);
  }
  {
    const kernels::ScopedPackingPrecision bf16(kernels::Precision::Bf16);
    const kernels::PackedConvWeights p = kernels::pack_conv_weights(narrow, wn.data());
    EXPECT_TRUE(p.winograd_source.empty());
    EXPECT_EQ(p.winograd.size(), 16u);
  }
  const kernels::WinogradSource source = kernels::winograd_prepare_source(narrow, wn.data(), 2);
  std::vector<float> x(input_size(deep)), y(output_size(deep));
  EXPECT_THROW(kernels::winograd_forward(deep, x.data(), source, nullptr, y.data(), kernels::ConvActivation::None,
                                         nullptr),
               std::invalid_argument);
  EXPECT_THROW(kernels::winograd_prepare_source(five, w5.data(), 4), std::invalid_argument);
}

// Training (conv2d_forward, conv2d_backward_input and conv2d_backward_weight with Auto): Winograd F(2x2, 3x3)
// for 3x3 stride-1 layers with 16 to 511 input channels, U made from the plain kernels at each call; the input
// gradient through the flipped, transposed kernels; the weight gradient in the transform domain
// (winograd_backward_weight), which Auto takes for wide layers only. All three exact on small integers against
// the reference: padding 0-2, odd map sizes (half-used tiles, whose outputs past the edge have no gradient), a
// 1x1 map, batch 3 (the weight gradient in one chunk and in chunks of one image, a budget below one image's
// transforms), every ISA, 1 and 2 threads.
class ScopedWinogradTraining {
 public:
  explicit ScopedWinogradTraining(bool on) : previous_(kernels::conv_winograd_training()) {
    kernels::set_conv_winograd_training(on);
  }
  ~ScopedWinogradTraining() { kernels::set_conv_winograd_training(previous_); }

 private:
  bool previous_;
};

TEST(Winograd, TrainingPassesEqualTheReferenceExactlyOnSmallIntegers) {
  Rng rng(31);
  const ScopedWinogradTraining on(true);
  for (const ConvGeometry& g : {geom3x3(3, 16, 5, 7, 24, 1), geom3x3(3, 19, 9, 33, 21, 0),
                                geom3x3(3, 24, 11, 17, 40, 2), geom3x3(2, 64, 6, 40, 48, 1),
                                geom3x3(3, 32, 1, 1, 16, 1)}) {
    const int64_t ny = output_size(g), nx = input_size(g), nw = weight_size(g);
    const auto x = small_ints(nx, rng), w = small_ints(nw, rng), b = small_ints(g.out_channels, rng);
    const auto gy = small_ints(ny, rng);
    const test::ReferencePasses ref = test::reference_passes(g, x, w, b, gy);
    const std::vector<float>&y_ref = ref.y, &gx_ref = ref.grad_x, &gw_ref = ref.grad_w;
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      for (int threads : {1, 2}) {
        ScopedNumThreads scoped_threads(threads);
        SCOPED_TRACE(g.to_string() + " isa " + kernels::isa_name(isa) + " threads " + std::to_string(threads));
        std::vector<float> y(ny, NAN), gx(nx, NAN), gw(nw, NAN);
        kernels::conv2d_forward(g, x.data(), w.data(), b.data(), y.data());
        EXPECT_EQ(y, y_ref);
        kernels::conv2d_backward_input(g, gy.data(), w.data(), gx.data());
        EXPECT_EQ(gx, gx_ref);
        kernels::winograd_backward_weight(g, x.data(), gy.data(), gw.data());
        EXPECT_EQ(gw, gw_ref);
        std::fill(gw.begin(), gw.end(), NAN);
        kernels::winograd_backward_weight(g, x.data(), gy.data(), gw.data(), /*chunk_floats=*/1);
        EXPECT_EQ(gw, gw_ref);
      }
    }
  }
  // Auto's weight gradient: Winograd from Cin Cout / (Cin + Cout) = 128 on (256 -> 256), the GEMM below; both
  // exact here, so both equal the reference.
  for (const ConvGeometry& g : {geom3x3(2, 256, 3, 5, 256, 1), geom3x3(2, 128, 3, 5, 128, 1)}) {
    const auto x = small_ints(input_size(g), rng), gy = small_ints(output_size(g), rng);
    std::vector<float> gw_ref(weight_size(g)), gw(weight_size(g), NAN);
    kernels::conv2d_backward_weight_reference<float>(g, x.data(), gy.data(), gw_ref.data());
    kernels::conv2d_backward_weight(g, x.data(), gy.data(), gw.data());
    EXPECT_EQ(gw, gw_ref) << g.to_string();
  }
  ConvGeometry strided = geom3x3(1, 16, 8, 8, 16, 1);
  strided.stride_h = strided.stride_w = 2;
  std::vector<float> buf(1024);
  EXPECT_THROW(kernels::winograd_backward_weight(strided, buf.data(), buf.data(), buf.data()), std::invalid_argument);
}

// Random floats: the training path's forward, input and weight gradients against the reference in double, within
// 4x the im2col GEMM's largest error on the same data (as the inference path's bound above); switched off, and for
// layers it does not take (512 input channels, stride 2, 8 channels), Auto gives the GEMM's bits; the weight
// gradient alone takes it from 512 input channels.
TEST(Winograd, TrainingPathWithinAFewTimesTheGemmErrorAndOffGivesTheGemm) {
  Rng rng(32);
  const ConvGeometry g = geom3x3(2, 256, 8, 16, 384, 1);
  const RandomLayer r = random_layer(g, rng);
  std::vector<float> gy(output_size(g));
  for (auto& v : gy) v = static_cast<float>(rng.uniform(-1.0, 1.0));
  std::vector<double> gyd(gy.begin(), gy.end()), wd(r.w.begin(), r.w.end()), gx_ref(input_size(g));
  kernels::conv2d_backward_input_reference<double>(g, gyd.data(), wd.data(), gx_ref.data());
  std::vector<double> xd(r.x.begin(), r.x.end()), gw_ref(weight_size(g));
  kernels::conv2d_backward_weight_reference<double>(g, xd.data(), gyd.data(), gw_ref.data());
  auto error_against = [](const std::vector<float>& got, const std::vector<double>& want) {
    double e = 0;
    for (size_t i = 0; i < got.size(); ++i) e = std::max(e, std::abs(got[i] - want[i]));
    return e;
  };
  auto gx_error = [&](const std::vector<float>& gx) { return error_against(gx, gx_ref); };
  std::vector<float> y_gemm(output_size(g)), gx_gemm(input_size(g)), gw_gemm(weight_size(g));
  std::vector<float> y(y_gemm.size()), gx(gx_gemm.size()), gw(gw_gemm.size());
  kernels::conv2d_forward(g, r.x.data(), r.w.data(), r.b.data(), y_gemm.data(), ConvAlgorithm::Im2colGemm);
  kernels::conv2d_backward_input(g, gy.data(), r.w.data(), gx_gemm.data(), ConvAlgorithm::Im2colGemm);
  kernels::conv2d_backward_weight(g, r.x.data(), gy.data(), gw_gemm.data(), ConvAlgorithm::Im2colGemm);
  {
    const ScopedWinogradTraining on(true);
    kernels::conv2d_forward(g, r.x.data(), r.w.data(), r.b.data(), y.data());
    kernels::conv2d_backward_input(g, gy.data(), r.w.data(), gx.data());
    kernels::conv2d_backward_weight(g, r.x.data(), gy.data(), gw.data());
  }
  const double fwd = r.max_error(y), fwd_gemm = r.max_error(y_gemm), bwd = gx_error(gx), bwd_gemm = gx_error(gx_gemm);
  const double wgt = error_against(gw, gw_ref), wgt_gemm = error_against(gw_gemm, gw_ref);
  std::printf("  training %s: max |error| forward winograd %.3g, gemm %.3g; input gradient %.3g, gemm %.3g; weight "
              "gradient %.3g, gemm %.3g\n",
              g.to_string().c_str(), fwd, fwd_gemm, bwd, bwd_gemm, wgt, wgt_gemm);
  EXPECT_NE(y, y_gemm);  // Winograd ran: its rounding differs from the GEMM's
  EXPECT_NE(gw, gw_gemm);
  EXPECT_LE(fwd, 4.0 * fwd_gemm);
  EXPECT_LE(bwd, 4.0 * bwd_gemm);
  EXPECT_LE(wgt, 4.0 * wgt_gemm);
  {
    const ScopedWinogradTraining off(false);
    kernels::conv2d_forward(g, r.x.data(), r.w.data(), r.b.data(), y.data());
    kernels::conv2d_backward_input(g, gy.data(), r.w.data(), gx.data());
    kernels::conv2d_backward_weight(g, r.x.data(), gy.data(), gw.data());
    EXPECT_EQ(y, y_gemm);
    EXPECT_EQ(gx, gx_gemm);
    EXPECT_EQ(gw, gw_gemm);
  }
  const ScopedWinogradTraining on(true);
  ConvGeometry deep = geom3x3(1, 512, 4, 8, 16, 1), strided = g, thin = geom3x3(1, 8, 8, 8, 32, 1);
  strided.stride_h = strided.stride_w = 2;
  for (const ConvGeometry& other : {deep, strided, thin}) {
    SCOPED_TRACE(other.to_string());
    const auto x = small_ints(input_size(other), rng), w = small_ints(weight_size(other), rng);
    std::vector<float> a(output_size(other)), c(output_size(other));
    for (auto& v : a) v = 0.5f;  // the GEMM and Auto must both overwrite it
    c = a;
    kernels::conv2d_forward(other, x.data(), w.data(), nullptr, a.data());
    kernels::conv2d_forward(other, x.data(), w.data(), nullptr, c.data(), ConvAlgorithm::Im2colGemm);
    EXPECT_EQ(a, c);
  }
  // The weight gradient takes Winograd from 512 input channels too (it makes no U): different bits from the
  // GEMM's, within 4x its error against the double reference.
  const ConvGeometry wide = geom3x3(1, 512, 4, 16, 512, 1);
  const RandomLayer wl = random_layer(wide, rng);
  std::vector<float> wide_gy(output_size(wide));
  for (auto& v : wide_gy) v = static_cast<float>(rng.uniform(-1.0, 1.0));
  std::vector<double> wxd(wl.x.begin(), wl.x.end()), wgyd(wide_gy.begin(), wide_gy.end()), wide_ref(weight_size(wide));
  kernels::conv2d_backward_weight_reference<double>(wide, wxd.data(), wgyd.data(), wide_ref.data());
  std::vector<float> wide_auto(weight_size(wide)), wide_gemm(weight_size(wide));
  kernels::conv2d_backward_weight(wide, wl.x.data(), wide_gy.data(), wide_auto.data());
  kernels::conv2d_backward_weight(wide, wl.x.data(), wide_gy.data(), wide_gemm.data(), ConvAlgorithm::Im2colGemm);
  EXPECT_NE(wide_auto, wide_gemm);
  EXPECT_LE(error_against(wide_auto, wide_ref), 4.0 * error_against(wide_gemm, wide_ref));
}

}  // namespace
}  // namespace omniloc
