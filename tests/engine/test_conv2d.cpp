// conv2d: every fast path against the scalar reference (exactly, on small integers, for every ISA), the
// reference's gradients against central differences in double, and the op against PyTorch.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "common/test_util.h"
#include "engine/autograd.h"
#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_reference.h"
#include "engine/kernels/cpu_features.h"
#include "engine/ops.h"
#include "engine/random.h"
#include "engine/safetensors.h"
#include "engine/threading.h"
#include "conv_test_util.h"

namespace omniloc {
namespace {

using kernels::ConvAlgorithm;
using kernels::ConvGeometry;

ConvGeometry geom(int64_t n, int64_t cin, int64_t h, int64_t w, int64_t cout, int64_t k, int64_t stride,
                  int64_t pad, int64_t dil = 1, int64_t groups = 1) {
  ConvGeometry g;
  g.batch = n, g.in_channels = cin, g.in_h = h, g.in_w = w, g.out_channels = cout;
  g.kernel_h = g.kernel_w = k;
  g.stride_h = g.stride_w = stride;
  g.pad_h = g.pad_w = pad;
  g.dilation_h = g.dilation_w = dil;
  g.groups = groups;
  return g;
}

using test::small_ints;  // -3..3: every sum below is exact in float

// Shapes that reach every path and every leftover: odd channel counts, widths around the vector widths (8, 16)
// and the 4-vector blocks (64), strides 1..3, dilation, padding 0..3, groups 1..64, depthwise 3/5/7.
std::vector<ConvGeometry> exact_cases() {
  std::vector<ConvGeometry> c = {
      geom(1, 3, 7, 9, 5, 3, 1, 1),        geom(2, 5, 9, 17, 7, 3, 2, 1),     geom(1, 4, 8, 8, 6, 1, 1, 0),
      geom(3, 7, 5, 33, 9, 1, 1, 0),       geom(1, 8, 9, 11, 16, 1, 2, 0),    geom(1, 6, 12, 13, 6, 3, 1, 2, 2, 2),
      geom(2, 8, 7, 10, 12, 3, 1, 1, 1, 4), geom(1, 128, 5, 9, 128, 3, 2, 1, 1, 64),
      geom(1, 3, 23, 31, 4, 11, 4, 2),     geom(1, 3, 12, 16, 5, 4, 4, 0),    geom(1, 4, 6, 10, 6, 2, 2, 0),
      geom(1, 2, 3, 3, 3, 5, 1, 2),        geom(1, 1, 1, 1, 1, 1, 1, 0),      geom(1, 64, 6, 70, 64, 3, 1, 1, 1, 2),
      geom(2, 12, 7, 19, 21, 3, 2, 1, 1, 3), geom(1, 16, 5, 33, 16, 1, 1, 0, 1, 4),
      // Batches of maps with >= 1024 output pixels: the training GEMMs per image on weights packed once
      // (smaller maps gather the batch into one GEMM: the cases above with batch > 1).
      geom(2, 6, 33, 40, 10, 3, 1, 1), geom(2, 5, 32, 33, 7, 1, 1, 0),
      // Stride-1 maps of >= 256 output pixels, whose input gradient runs as the flipped-kernel forward: padding
      // 0 (the transposed one K - 1) and K - 1 (the transposed one 0), a 5x5 kernel.
      geom(1, 4, 20, 30, 5, 5, 1, 0), geom(1, 3, 17, 19, 2, 3, 1, 2),
  };
  // Depthwise: kernel 3/5/7, strides 1..3, dilation 1..2, widths 1..70.
  for (int64_t k : {3, 5, 7})
    for (int64_t s : {1, 2, 3})
      for (int64_t w : {1, 5, 16, 17, 33, 70}) c.push_back(geom(2, 3, 6 + k, w + k / 2, 3, k, s, k / 2, 1, 3));
  // Depthwise on maps a few AVX-512 vectors wide (the narrow-map kernel: masked rows, lane permutes): the
  // real 4x16 maps, heights around its 4-row blocks, no padding (out_w < in_w) and padding smaller than k / 2.
  for (int64_t k : {3, 5, 7}) {
    c.push_back(geom(1, 5, 4, 16, 5, k, 1, k / 2, 1, 5));
    c.push_back(geom(1, 5, 9, 16, 5, k, 1, k / 2, 1, 5));
    c.push_back(geom(1, 5, 1, 16, 5, k, 1, k / 2, 1, 5));
    c.push_back(geom(2, 3, k + 2, 16, 3, k, 1, 0, 1, 3));
    c.push_back(geom(1, 4, 6, 11, 4, k, 1, 1, 1, 4));
    // Stride 2 onto one output vector (8x32 -> 4x16), odd and ragged input widths, padding below k / 2.
    c.push_back(geom(1, 4, 8, 32, 4, k, 2, k / 2, 1, 4));
    c.push_back(geom(1, 4, 9, 27, 4, k, 2, k / 2, 1, 4));
    c.push_back(geom(1, 4, 11, 13, 4, k, 2, 1, 1, 4));
    // Rows of four vectors (MobileNetV3's 16x64 maps) and a ragged last vector.
    c.push_back(geom(1, 3, 6, 64, 3, k, 1, k / 2, 1, 3));
    c.push_back(geom(1, 3, 5, 57, 3, k, 1, 1, 1, 3));
  }
  // A stem (3 -> 14, 3x3 stride 2, one group of one image, 2.4 M multiply-adds): two threads share the
  // grouped kernel's single task by rows (33 output rows: 16 and 17), with a ragged block of two channels.
  c.push_back(geom(1, 3, 66, 384, 14, 3, 2, 1));
  // Stems whose padded planes outgrow kBandedScratchBytes: one thread fills and computes them in bands of 8
  // output rows (66 and 46 of them: ragged last bands), stride 2 and AlexNet's 11x11 stride 4.
  c.push_back(geom(1, 3, 131, 515, 16, 3, 2, 1));
  c.push_back(geom(1, 3, 190, 300, 8, 11, 4, 2));
  c.push_back(geom(1, 5, 11, 20, 5, 3, 1, 2, 2, 5));
  c.push_back(geom(1, 4, 9, 40, 4, 3, 2, 0, 1, 4));
  c.push_back(geom(1, 6, 8, 25, 6, 7, 1, 3, 1, 6));
  // An asymmetric one: 3x5 kernel, stride (2, 1), pad (1, 2), dilation (1, 2).
  ConvGeometry a = geom(2, 4, 10, 13, 6, 3, 2, 1, 1, 2);
  a.kernel_w = 5, a.stride_w = 1, a.pad_w = 2, a.dilation_w = 2;
  c.push_back(a);
  return c;
}

TEST(ConvKernels, EveryFastPathEqualsTheReferenceExactlyOnSmallIntegers) {
  Rng rng(11);
  for (const ConvGeometry& g : exact_cases()) {
    ASSERT_NO_THROW(g.validate()) << g.to_string();
    const int64_t nx = test::input_size(g), nw = test::weight_size(g), ny = test::output_size(g);
    const auto x = small_ints(nx, rng), w = small_ints(nw, rng), b = small_ints(g.out_channels, rng);
    const auto gy = small_ints(ny, rng);
    const test::ReferencePasses ref = test::reference_passes(g, x, w, b, gy);
    const std::vector<float>&y_ref = ref.y, &gx_ref = ref.grad_x, &gw_ref = ref.grad_w;
    std::vector<float> gb_ref(g.out_channels);
    kernels::conv2d_backward_bias_reference<float>(g, gy.data(), gb_ref.data());
    std::vector<float> relu_ref = y_ref;
    for (auto& v : relu_ref) v = v > 0 ? v : 0;
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      for (ConvAlgorithm algo : {ConvAlgorithm::Auto, ConvAlgorithm::Pointwise, ConvAlgorithm::Im2colGemm,
                                 ConvAlgorithm::Depthwise, ConvAlgorithm::Grouped, ConvAlgorithm::Winograd}) {
        if (!kernels::conv_algorithm_supports(algo, g)) continue;
        for (int threads : {1, 2}) {
          ScopedNumThreads scoped_threads(threads);
          SCOPED_TRACE(g.to_string() + " isa " + kernels::isa_name(isa) + " algo " +
                       kernels::conv_algorithm_name(algo) + " threads " + std::to_string(threads));
          std::vector<float> y(ny, NAN), gx(nx, NAN), gw(nw, NAN), gb(g.out_channels, NAN);
          kernels::conv2d_forward(g, x.data(), w.data(), b.data(), y.data(), algo);
          EXPECT_EQ(y, y_ref);
          kernels::conv2d_forward(g, x.data(), w.data(), b.data(), y.data(), algo, kernels::ConvActivation::Relu);
          EXPECT_EQ(y, relu_ref);
          kernels::conv2d_backward_input(g, gy.data(), w.data(), gx.data(), algo);
          EXPECT_EQ(gx, gx_ref);
          kernels::conv2d_backward_weight(g, x.data(), gy.data(), gw.data(), algo);
          EXPECT_EQ(gw, gw_ref);
          kernels::conv2d_backward_bias(g, gy.data(), gb.data());
          EXPECT_EQ(gb, gb_ref);
        }
      }
    }
  }
}

// The inference path (weights packed once, the im2col panel gathered straight into the GEMM's B panels, bias,
// residual and ReLU in the epilogue) against the reference, exactly on small integers, for every ISA and 1 and 2 threads. Beyond the shapes
// above: K deeper than one K block (1170 > 1024), panels of 32 pixels spanning several output rows (Wo 9,
// 23), stride 2 with odd sizes, and enough work for the GEMM to thread.
TEST(ConvKernels, PackedInferencePathEqualsTheReferenceExactlyOnSmallIntegers) {
  Rng rng(12);
  std::vector<ConvGeometry> cases = exact_cases();
  cases.push_back(geom(1, 130, 10, 45, 40, 3, 1, 1));
  cases.push_back(geom(2, 33, 17, 23, 70, 3, 2, 1));
  cases.push_back(geom(1, 3, 37, 51, 64, 7, 2, 3));
  cases.push_back(geom(1, 96, 9, 23, 100, 1, 1, 0));
  cases.push_back(geom(1, 64, 6, 9, 130, 3, 1, 1, 1, 2));  // grouped, 65 outputs a group: per-group GEMMs
  cases.push_back(geom(2, 96, 1, 1, 24, 1, 1, 0));         // an SE block's 1x1 output: the vector path
  for (const ConvGeometry& g : cases) {
    const int64_t nx = g.batch * g.in_channels * g.in_h * g.in_w;
    const int64_t nw = g.out_channels * g.in_per_group() * g.kernel_area();
    const int64_t ny = g.batch * g.out_channels * g.out_h() * g.out_w();
    const auto x = small_ints(nx, rng), w = small_ints(nw, rng), b = small_ints(g.out_channels, rng);
    std::vector<float> y_ref(ny);
    kernels::conv2d_forward_reference<float>(g, x.data(), w.data(), b.data(), y_ref.data());
    std::vector<float> relu_ref = y_ref;
    for (auto& v : relu_ref) v = v > 0 ? v : 0;
    const auto residual = small_ints(ny, rng);
    std::vector<float> residual_ref(ny);
    for (int64_t i = 0; i < ny; ++i) residual_ref[i] = std::max(0.0f, y_ref[i] + residual[i]);
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      const kernels::PackedConvWeights packed = kernels::pack_conv_weights(g, w.data());
      for (int threads : {1, 2}) {
        ScopedNumThreads scoped_threads(threads);
        SCOPED_TRACE(g.to_string() + " isa " + kernels::isa_name(isa) + " threads " + std::to_string(threads));
        std::vector<float> y(ny, NAN);
        kernels::conv2d_forward_packed(g, x.data(), packed, w.data(), b.data(), y.data());
        EXPECT_EQ(y, y_ref);
        kernels::conv2d_forward_packed(g, x.data(), packed, w.data(), nullptr, y.data(),
                                       kernels::ConvActivation::Relu);
        std::vector<float> y_nobias(ny);
        kernels::conv2d_forward_reference<float>(g, x.data(), w.data(), nullptr, y_nobias.data());
        for (auto& v : y_nobias) v = v > 0 ? v : 0;
        EXPECT_EQ(y, y_nobias);
        // A residual block's end: relu(conv + bias + identity), the sum in the epilogue.
        kernels::conv2d_forward_packed(g, x.data(), packed, w.data(), b.data(), y.data(),
                                       kernels::ConvActivation::Relu, residual.data());
        EXPECT_EQ(y, residual_ref);
      }
    }
  }
}

TEST(ConvKernels, AutoPicksTheDirectKernelsForTheirShapes) {
  EXPECT_EQ(kernels::choose_conv_algorithm(geom(1, 64, 8, 8, 64, 3, 1, 1, 1, 64)), ConvAlgorithm::Depthwise);
  EXPECT_EQ(kernels::choose_conv_algorithm(geom(1, 64, 8, 8, 128, 1, 1, 0)), ConvAlgorithm::Pointwise);
  EXPECT_EQ(kernels::choose_conv_algorithm(geom(1, 64, 8, 8, 128, 1, 2, 0)), ConvAlgorithm::Im2colGemm);
  EXPECT_EQ(kernels::choose_conv_algorithm(geom(1, 256, 8, 8, 256, 3, 1, 1, 1, 64)), ConvAlgorithm::Grouped);
  EXPECT_EQ(kernels::choose_conv_algorithm(geom(1, 64, 8, 8, 64, 3, 1, 1)), ConvAlgorithm::Im2colGemm);
  EXPECT_THROW(kernels::conv2d_forward(geom(1, 4, 8, 8, 4, 3, 1, 1), nullptr, nullptr, nullptr, nullptr,
                                       ConvAlgorithm::Depthwise),
               std::invalid_argument);
}

// The grouped direct kernels (forward and both backward parts) on ResNeXt's group widths 4, 8, 16 and 32 (fewer
// than its 64 groups: the kernels treat every group alike, and the reference is slow), stride 1 and 2, exactly
// against the reference on small integers, every ISA, 1 and 2 threads. The maps reach both tilings of the weight
// gradient: whole images per pass, with a last chunk of fewer images (16-wide groups on 8x30, batch 6: chunks of
// 5 with AVX-512), and bands of rows of one image (4-wide groups on a 40x70 map); and single images big enough
// for two threads: 4-wide groups on 16x64, 8-wide at stride 2 (17 output rows), dilation 2 with padding 2.
TEST(ConvKernels, GroupedKernelsOnResNeXtGroupWidthsEqualTheReferenceExactly) {
  Rng rng(13);
  const std::vector<ConvGeometry> cases = {
      geom(2, 16, 40, 70, 16, 3, 1, 1, 1, 4),   geom(5, 64, 9, 21, 64, 3, 2, 1, 1, 8),
      geom(6, 64, 8, 30, 64, 3, 1, 1, 1, 4),    geom(3, 128, 4, 16, 128, 3, 1, 1, 1, 4),
      geom(2, 128, 7, 9, 128, 3, 2, 1, 1, 4),   geom(1, 256, 5, 9, 256, 3, 1, 1, 1, 64),
      geom(1, 128, 16, 64, 128, 3, 1, 1, 1, 32), geom(1, 128, 33, 40, 128, 3, 2, 1, 1, 16),
      geom(1, 64, 20, 64, 64, 3, 1, 2, 2, 16),
  };
  for (const ConvGeometry& g : cases) {
    ASSERT_EQ(kernels::choose_conv_algorithm(g), ConvAlgorithm::Grouped) << g.to_string();
    const int64_t nx = test::input_size(g), nw = test::weight_size(g), ny = test::output_size(g);
    const auto x = small_ints(nx, rng), w = small_ints(nw, rng), gy = small_ints(ny, rng);
    const test::ReferencePasses ref = test::reference_passes(g, x, w, {}, gy);
    const std::vector<float>&y_ref = ref.y, &gx_ref = ref.grad_x, &gw_ref = ref.grad_w;
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      for (int threads : {1, 2}) {
        ScopedNumThreads scoped_threads(threads);
        SCOPED_TRACE(g.to_string() + " isa " + kernels::isa_name(isa) + " threads " + std::to_string(threads));
        std::vector<float> y(ny, NAN), gx(nx, NAN), gw(nw, NAN);
        kernels::conv2d_forward(g, x.data(), w.data(), nullptr, y.data());
        EXPECT_EQ(y, y_ref);
        kernels::conv2d_backward_input(g, gy.data(), w.data(), gx.data());
        EXPECT_EQ(gx, gx_ref);
        kernels::conv2d_backward_weight(g, x.data(), gy.data(), gw.data());
        EXPECT_EQ(gw, gw_ref);
      }
    }
  }
}

// The grouped kernels' gradients on random floats against central differences of L = sum(conv(x, w) * r)
// computed in double with the reference. L is linear in x and in w, so the differences are exact up to double
// rounding (~1e-11 here) and the gap is the float kernels' rounding: a sum of at most N * Ho * Wo = 2 * 63 terms
// of size ~1 (grad w) or Cout/G * Kh * Kw = 72 (grad x) has error below ~1e-5 relative; 1e-4 * (1 + |numeric|)
// leaves a margin while any wrong or missing term (size ~0.1 or more) fails. Every 29th entry is checked.
TEST(ConvKernels, GroupedGradientsMatchCentralDifferencesInDouble) {
  Rng rng(14);
  for (const ConvGeometry& g : {geom(2, 32, 7, 9, 32, 3, 1, 1, 1, 4), geom(1, 64, 7, 9, 64, 3, 2, 1, 1, 8)}) {
    SCOPED_TRACE(g.to_string());
    const int64_t nx = g.batch * g.in_channels * g.in_h * g.in_w;
    const int64_t nw = g.out_channels * g.in_per_group() * g.kernel_area();
    const int64_t ny = g.batch * g.out_channels * g.out_h() * g.out_w();
    std::vector<float> xf(nx), wf(nw), rf(ny);
    for (auto& v : xf) v = static_cast<float>(rng.normal());
    for (auto& v : wf) v = static_cast<float>(rng.normal());
    for (auto& v : rf) v = static_cast<float>(rng.normal());
    std::vector<double> x(xf.begin(), xf.end()), w(wf.begin(), wf.end()), r(rf.begin(), rf.end());
    auto loss = [&]() {
      std::vector<double> y(ny);
      kernels::conv2d_forward_reference<double>(g, x.data(), w.data(), nullptr, y.data());
      double s = 0;
      for (int64_t i = 0; i < ny; ++i) s += y[i] * r[i];
      return s;
    };
    std::vector<float> gx(nx), gw(nw);
    kernels::conv2d_backward_input(g, rf.data(), wf.data(), gx.data(), ConvAlgorithm::Grouped);
    kernels::conv2d_backward_weight(g, xf.data(), rf.data(), gw.data(), ConvAlgorithm::Grouped);
    const test::CentralDifferences every_29th{.eps = 1e-3, .abs_tol = 1e-4, .rel_tol = 1e-4, .stride = 29};
    test::expect_central_differences(x, gx, loss, every_29th, "grad_x");
    test::expect_central_differences(w, gw, loss, every_29th, "grad_w");
  }
}

// The reference is linear in x and in w, so central differences in double are exact up to rounding: the
// analytic gradients of L = sum(y * r) must match them to 1e-7 relative.
TEST(ConvKernels, ReferenceGradientsMatchCentralDifferencesInDouble) {
  Rng rng(5);
  for (const ConvGeometry& g : {geom(2, 4, 6, 7, 6, 3, 2, 1, 1, 2), geom(1, 3, 7, 5, 3, 3, 1, 2, 2, 3),
                                geom(1, 2, 9, 9, 3, 5, 3, 1), geom(2, 3, 4, 5, 2, 1, 1, 0)}) {
    SCOPED_TRACE(g.to_string());
    const int64_t nx = g.batch * g.in_channels * g.in_h * g.in_w;
    const int64_t nw = g.out_channels * g.in_per_group() * g.kernel_area();
    const int64_t ny = g.batch * g.out_channels * g.out_h() * g.out_w();
    auto randv = [&](int64_t n) {
      std::vector<double> v(static_cast<size_t>(n));
      for (auto& e : v) e = rng.normal();
      return v;
    };
    std::vector<double> x = randv(nx), w = randv(nw), b = randv(g.out_channels), r = randv(ny);
    auto loss = [&]() {
      std::vector<double> y(ny);
      kernels::conv2d_forward_reference<double>(g, x.data(), w.data(), b.data(), y.data());
      double s = 0;
      for (int64_t i = 0; i < ny; ++i) s += y[i] * r[i];
      return s;
    };
    std::vector<double> gx(nx), gw(nw), gb(g.out_channels);
    kernels::conv2d_backward_input_reference<double>(g, r.data(), w.data(), gx.data());
    kernels::conv2d_backward_weight_reference<double>(g, x.data(), r.data(), gw.data());
    kernels::conv2d_backward_bias_reference<double>(g, r.data(), gb.data());
    const test::CentralDifferences every{.eps = 1e-4, .abs_tol = 1e-7, .rel_tol = 1e-7};
    test::expect_central_differences(x, gx, loss, every, "grad_x");
    test::expect_central_differences(w, gw, loss, every, "grad_w");
    test::expect_central_differences(b, gb, loss, every, "grad_b");
  }
}

// ---- the op against PyTorch ---------------------------------------------------------------------------------

Tensor tensor_of(const SafetensorsFile& f, const std::string& name) {
  const RawTensor* t = f.find(name);
  if (!t) throw std::runtime_error("oracle file lacks " + name);
  return t->to_float_tensor();
}

// Tolerance: 1e-4 of the reference's scale. The references are exact float64 results of float32 inputs;
// float32 accumulation over at most a few thousand terms (grad_w sums N * Ho * Wo products) stays well inside.
TEST(ConvVsTorch, ForwardAndAllGradientsOnAwkwardShapes) {
  ASSERT_TRUE(test::have_torch());
  const std::string path = test::temp_dir() + "/conv.safetensors";
  test::run_python("ref_conv_ops.py", {"conv", path});
  const SafetensorsFile f = read_safetensors(path);
  const auto cases = nlohmann::json::parse(f.metadata.at("cases"));
  ASSERT_GE(cases.size(), 20u);
  for (size_t i = 0; i < cases.size(); ++i) {
    const auto& c = cases[i];
    const std::string p = std::to_string(i) + ".";
    SCOPED_TRACE(c.dump());
    Tensor x = tensor_of(f, p + "x").set_requires_grad(true);
    Tensor w = tensor_of(f, p + "w").set_requires_grad(true);
    Tensor b = c["bias"].get<bool>() ? tensor_of(f, p + "b").set_requires_grad(true) : Tensor();
    ops::Conv2dOptions o;
    o.stride_h = c["stride"][0], o.stride_w = c["stride"][1];
    o.pad_h = c["pad"][0], o.pad_w = c["pad"][1];
    o.dilation_h = c["dilation"][0], o.dilation_w = c["dilation"][1];
    o.groups = c["groups"];
    Tensor y = ops::conv2d(x, w, b, o);
    EXPECT_TRUE(test::close_to_scale(y, tensor_of(f, p + "y"), 1e-4));
    backward(y, tensor_of(f, p + "gy"));
    ASSERT_TRUE(x.grad().defined());
    EXPECT_TRUE(test::close_to_scale(x.grad(), tensor_of(f, p + "gx"), 1e-4)) << "grad x";
    EXPECT_TRUE(test::close_to_scale(w.grad(), tensor_of(f, p + "gw"), 1e-4)) << "grad w";
    if (b.defined()) {
      EXPECT_TRUE(test::close_to_scale(b.grad(), tensor_of(f, p + "gb"), 1e-4)) << "grad b";
    }
  }
}

// The inference op: the same numbers as conv2d (same kernels, the packing changes no sum's order within a
// K block, so on these random floats the results agree to float rounding: 1e-5 of the output scale), the
// ReLU fused, and a clear refusal when something needs a gradient.
TEST(Conv2dOp, InferenceOpMatchesConv2dAndRefusesATapedInput) {
  Rng rng(5);
  Tensor x = Tensor::randn({2, 20, 11, 37}, rng), w = Tensor::randn({48, 20, 3, 3}, rng), b = Tensor::randn({48}, rng);
  const ops::Conv2dOptions o{.stride_h = 2, .stride_w = 2, .pad_h = 1, .pad_w = 1};
  const kernels::PackedConvWeights packed = ops::pack_conv2d_weight(w, o);
  const Tensor y_ref = ops::conv2d(x, w, b, o);
  EXPECT_TRUE(test::close_to_scale(ops::conv2d_inference(x, w, packed, b, o), y_ref, 1e-5));
  EXPECT_TRUE(test::close_to_scale(ops::conv2d_inference(x, w, packed, b, o, true), ops::relu(y_ref), 1e-5));
  w.set_requires_grad(true);
  EXPECT_THROW(ops::conv2d_inference(x, w, packed, b, o), std::logic_error);
  NoGradGuard no_grad;
  EXPECT_NO_THROW(ops::conv2d_inference(x, w, packed, b, o));
}

TEST(Conv2dOp, NonContiguousInputGetsItsGradientThroughTheView) {
  Rng rng(3);
  // x as the transpose (H <-> W) of a contiguous buffer.
  Tensor base = Tensor::randn({1, 2, 5, 4}, rng).set_requires_grad(true);
  Tensor xt = Tensor::make(base.storage(), 0, {1, 2, 4, 5}, {40, 20, 1, 4});
  xt.set_requires_grad(true);
  Tensor w = Tensor::randn({3, 2, 3, 3}, rng);
  Tensor y = ops::conv2d(xt, w, Tensor(), {.pad_h = 1, .pad_w = 1});
  Tensor y_ref = ops::conv2d(xt.clone(), w, Tensor(), {.pad_h = 1, .pad_w = 1});
  EXPECT_EQ(y.to_vector(), y_ref.to_vector());
  backward(ops::sum(y));
  ASSERT_TRUE(xt.grad().defined());
  EXPECT_EQ(xt.grad().shape(), (Shape{1, 2, 4, 5}));
}

TEST(Conv2dOp, BadShapesThrowWithContext) {
  Tensor x = Tensor::zeros({1, 4, 8, 8});
  EXPECT_THROW(ops::conv2d(x, Tensor::zeros({4, 3, 3, 3}), Tensor(), {}), std::invalid_argument);
  EXPECT_THROW(ops::conv2d(x, Tensor::zeros({6, 2, 3, 3}), Tensor(), {.groups = 3}), std::invalid_argument);
  EXPECT_THROW(ops::conv2d(x, Tensor::zeros({4, 4, 9, 9}), Tensor(), {}), std::invalid_argument);
  EXPECT_THROW(ops::conv2d(x, Tensor::zeros({4, 4, 3, 3}), Tensor::zeros({5}), {}), std::invalid_argument);
  EXPECT_THROW(ops::conv2d(x, Tensor::zeros({4, 4, 3, 3}), Tensor(), {.stride_h = 0}), std::invalid_argument);
  EXPECT_THROW(ops::conv2d(Tensor::zeros({4, 8, 8}), Tensor::zeros({4, 4, 3, 3}), Tensor(), {}),
               std::invalid_argument);
  try {
    ops::conv2d(x, Tensor::zeros({4, 3, 3, 3}), Tensor(), {});
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("[1, 4, 8, 8]"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace omniloc
