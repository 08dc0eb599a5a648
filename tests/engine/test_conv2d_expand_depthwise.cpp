// The fused expansion 1x1 + depthwise kernel (conv2d_expand_depthwise.h) against its oracle, the two
// convolutions by the scalar reference (conv2d_forward_reference, then the element-wise ops' activation), for
// every ISA the CPU has and 1 and 2 threads. Exact on small integers when the expansion's activation is None
// or ReLU: every product and partial sum is then an integer below 2^24 (|x|, |w| <= 3, Cin <= 40, 49 taps), so
// the order of the sums cannot matter. With Hardswish after the expansion the depthwise sums multiples of 1/6
// in another order than the reference: within 1e-5 of the sum of the terms' magnitudes (a float sum of n <= 49
// terms is within n * 2^-24 of that sum, 3e-6 of it).
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_expand_depthwise.h"
#include "engine/kernels/conv2d_reference.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/pointwise.h"
#include "engine/random.h"
#include "engine/threading.h"

namespace omniloc {
namespace {

using kernels::ConvActivation;
using kernels::ConvGeometry;

struct Case {
  int64_t batch, cin, ce, h, w, k, stride, pad, dilation = 1;
};

ConvGeometry depthwise_of(const Case& c) {
  ConvGeometry g;
  g.batch = c.batch, g.in_channels = g.out_channels = g.groups = c.ce;
  g.in_h = c.h, g.in_w = c.w;
  g.kernel_h = g.kernel_w = c.k;
  g.stride_h = g.stride_w = c.stride;
  g.pad_h = g.pad_w = c.pad;
  g.dilation_h = g.dilation_w = c.dilation;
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
    default: break;  // the MobileNetV3 blocks' activations are the ones above
  }
  return v;
}

struct Reference {
  std::vector<float> y;      // the two convolutions, as written
  std::vector<float> y_abs;  // the depthwise on |expanded| and |weights|: the magnitude of its terms' sum
};

Reference reference(const Case& c, const std::vector<float>& x, const std::vector<float>& we, const float* be,
                    ConvActivation act_e, const std::vector<float>& wd, const float* bd, ConvActivation act_d) {
  ConvGeometry ge;
  ge.batch = c.batch, ge.in_channels = c.cin, ge.out_channels = c.ce, ge.in_h = c.h, ge.in_w = c.w;
  std::vector<float> e(static_cast<size_t>(c.batch * c.ce * c.h * c.w));
  kernels::conv2d_forward_reference<float>(ge, x.data(), we.data(), be, e.data());
  for (float& v : e) v = activate(act_e, v);
  const ConvGeometry gd = depthwise_of(c);
  Reference r;
  r.y.resize(static_cast<size_t>(c.batch * c.ce * gd.out_h() * gd.out_w()));
  r.y_abs.resize(r.y.size());
  kernels::conv2d_forward_reference<float>(gd, e.data(), wd.data(), bd, r.y.data());
  for (float& v : r.y) v = activate(act_d, v);
  std::vector<float> e_abs(e.size()), wd_abs(wd.size()), bd_abs(static_cast<size_t>(c.ce), 0.0f);
  for (size_t i = 0; i < e.size(); ++i) e_abs[i] = std::fabs(e[i]);
  for (size_t i = 0; i < wd.size(); ++i) wd_abs[i] = std::fabs(wd[i]);
  if (bd)
    for (int64_t i = 0; i < c.ce; ++i) bd_abs[static_cast<size_t>(i)] = std::fabs(bd[i]);
  kernels::conv2d_forward_reference<float>(gd, e_abs.data(), wd_abs.data(), bd_abs.data(), r.y_abs.data());
  return r;
}

// Odd channel counts (remainders of the 8- and 4-channel tiles and of the 16-channel blocks), widths that are
// not a multiple of the vector width, stride 2 and 3 with odd inputs, dilation, no padding, a single pixel,
// maps tall enough for several bands (the last one shorter), the real MobileNetV3 blocks' kernel sizes; and rows
// wide enough for the expansion's stores straight into the padded rows (at least 64 pixels on AVX-512): stride
// 1 and 2, odd and even padding, whole tiles, pairs or single vectors and single pixels after them.
std::vector<Case> cases() {
  return {{1, 16, 64, 13, 37, 3, 2, 1},   {2, 24, 72, 9, 33, 5, 2, 2},  {1, 16, 16, 12, 20, 3, 1, 1},
          {1, 7, 13, 5, 17, 3, 1, 1},     {1, 40, 120, 6, 18, 5, 1, 2}, {1, 3, 20, 1, 1, 3, 1, 1},
          {1, 8, 24, 7, 9, 7, 1, 3},      {1, 16, 64, 70, 40, 3, 2, 1}, {1, 16, 32, 100, 64, 3, 1, 1},
          {1, 5, 10, 11, 14, 3, 3, 1},    {1, 6, 12, 9, 15, 3, 1, 2, 2}, {1, 4, 8, 6, 9, 3, 2, 0},
          {2, 12, 36, 8, 16, 5, 2, 2},    {1, 9, 19, 23, 31, 5, 1, 2},  {1, 16, 29, 10, 101, 3, 2, 1},
          {2, 8, 24, 9, 83, 5, 2, 2},     {1, 6, 13, 7, 77, 7, 1, 3},   {1, 5, 11, 5, 130, 3, 1, 1},
          {1, 4, 7, 6, 96, 3, 2, 0}};
}

TEST(ConvExpandDepthwise, EqualsTheTwoReferenceConvolutionsForEveryIsa) {
  Rng rng(31);
  for (const Case& c : cases()) {
    const ConvGeometry gd = depthwise_of(c);
    const auto x = small_ints(c.batch * c.cin * c.h * c.w, rng);
    const auto we = small_ints(c.ce * c.cin, rng), wd = small_ints(c.ce * c.k * c.k, rng);
    const auto be = small_ints(c.ce, rng), bd = small_ints(c.ce, rng);
    for (ConvActivation act_e : {ConvActivation::None, ConvActivation::Relu, ConvActivation::Hardswish})
      for (ConvActivation act_d : {ConvActivation::Relu, ConvActivation::Hardswish})
        for (bool with_bias : {false, true}) {
          const float* be_p = with_bias ? be.data() : nullptr;
          const float* bd_p = with_bias ? bd.data() : nullptr;
          const Reference ref = reference(c, x, we, be_p, act_e, wd, bd_p, act_d);
          const bool exact = act_e != ConvActivation::Hardswish;
          for (kernels::Isa isa : kernels::supported_isas()) {
            kernels::ScopedIsa scoped(isa);
            for (int threads : {1, 2}) {
              ScopedNumThreads scoped_threads(threads);
              SCOPED_TRACE(gd.to_string() + " Cin " + std::to_string(c.cin) + " expand " +
                           kernels::conv_activation_name(act_e) + " depthwise " +
                           kernels::conv_activation_name(act_d) + " bias " + std::to_string(with_bias) + " isa " +
                           kernels::isa_name(isa) + " threads " + std::to_string(threads));
              std::vector<float> y(ref.y.size(), NAN);
              kernels::expand_depthwise_forward({.depthwise = gd, .in_channels = c.cin, .x = x.data(),
                                                 .expand_weight = we.data(), .expand_bias = be_p,
                                                 .expand_activation = act_e, .depthwise_weight = wd.data(),
                                                 .depthwise_bias = bd_p, .depthwise_activation = act_d,
                                                 .y = y.data()});
              if (exact) {
                ASSERT_EQ(y, ref.y);
              } else {
                for (size_t i = 0; i < y.size(); ++i)
                  ASSERT_NEAR(y[i], ref.y[i], 1e-5f * ref.y_abs[i] + 1e-6f) << "at " << i;
              }
            }
          }
        }
  }
}

// The block's three convolutions in one pass (the projection, with or without an expansion before the
// depthwise) against the reference convolutions one after the other: exact on small integers (activations None
// and ReLU; Cin <= 24, Ce <= 72: the largest sum, 72 * 3 * (9 * 3 * (24 * 9 + 3)), is below 2^24), with residual
// and without, several bands and both work splits (1 and 2 threads), every ISA.
TEST(ConvExpandDepthwise, ProjectedEqualsTheThreeReferenceConvolutions) {
  Rng rng(32);
  struct Projected {
    Case c;
    bool expand;
    int64_t cout;
  };
  const std::vector<Projected> cases = {
      {{1, 16, 64, 13, 37, 3, 2, 1}, true, 24},  {{1, 24, 72, 12, 40, 3, 1, 1}, true, 24},
      {{1, 16, 64, 10, 101, 3, 2, 1}, true, 13}, {{2, 8, 24, 9, 83, 3, 1, 1}, true, 8},
      {{1, 7, 13, 5, 17, 3, 1, 1}, true, 1},     {{1, 16, 32, 33, 64, 3, 1, 1}, true, 16},
      {{1, 16, 16, 12, 20, 3, 1, 1}, false, 16}, {{1, 16, 16, 40, 130, 3, 1, 1}, false, 16},
      {{2, 12, 12, 9, 33, 3, 2, 1}, false, 20},  {{1, 5, 5, 6, 9, 5, 1, 2}, false, 7}};
  for (const Projected& pc : cases) {
    const Case& c = pc.c;
    const ConvGeometry gd = depthwise_of(c);
    const int64_t ho = gd.out_h(), wo = gd.out_w(), ny = c.batch * pc.cout * ho * wo;
    const auto x = small_ints(c.batch * c.cin * c.h * c.w, rng);
    const auto we = small_ints(c.ce * c.cin, rng), wd = small_ints(c.ce * c.k * c.k, rng);
    const auto wp = small_ints(pc.cout * c.ce, rng), residual = small_ints(ny, rng);
    const auto be = small_ints(c.ce, rng), bd = small_ints(c.ce, rng), bp = small_ints(pc.cout, rng);
    for (ConvActivation act_p : {ConvActivation::None, ConvActivation::Relu})
      for (bool with_residual : {false, true}) {
        // The reference: expansion (ReLU), depthwise (ReLU), projection, + residual, activation.
        std::vector<float> e = x;
        if (pc.expand) {
          ConvGeometry ge;
          ge.batch = c.batch, ge.in_channels = c.cin, ge.out_channels = c.ce, ge.in_h = c.h, ge.in_w = c.w;
          e.assign(static_cast<size_t>(c.batch * c.ce * c.h * c.w), 0.0f);
          kernels::conv2d_forward_reference<float>(ge, x.data(), we.data(), be.data(), e.data());
          for (float& v : e) v = activate(ConvActivation::Relu, v);
        }
        std::vector<float> d(static_cast<size_t>(c.batch * c.ce * ho * wo));
        kernels::conv2d_forward_reference<float>(gd, e.data(), wd.data(), bd.data(), d.data());
        for (float& v : d) v = activate(ConvActivation::Relu, v);
        ConvGeometry gp;
        gp.batch = c.batch, gp.in_channels = c.ce, gp.out_channels = pc.cout, gp.in_h = ho, gp.in_w = wo;
        std::vector<float> want(static_cast<size_t>(ny));
        kernels::conv2d_forward_reference<float>(gp, d.data(), wp.data(), bp.data(), want.data());
        for (int64_t i = 0; i < ny; ++i)
          want[i] = activate(act_p, want[i] + (with_residual ? residual[i] : 0.0f));
        for (kernels::Isa isa : kernels::supported_isas()) {
          kernels::ScopedIsa scoped(isa);
          for (int threads : {1, 2}) {
            ScopedNumThreads scoped_threads(threads);
            SCOPED_TRACE(gd.to_string() + " Cin " + std::to_string(c.cin) + (pc.expand ? " expanded" : " as is") +
                         " Cout " + std::to_string(pc.cout) + " " + kernels::conv_activation_name(act_p) +
                         (with_residual ? " residual" : "") + " isa " + kernels::isa_name(isa) + " threads " +
                         std::to_string(threads));
            std::vector<float> y(static_cast<size_t>(ny), NAN);
            kernels::expand_depthwise_forward(
                {.depthwise = gd, .in_channels = c.cin, .x = x.data(), .expand_weight = pc.expand ? we.data() : nullptr,
                 .expand_bias = be.data(), .expand_activation = ConvActivation::Relu, .depthwise_weight = wd.data(),
                 .depthwise_bias = bd.data(), .depthwise_activation = ConvActivation::Relu, .project_weight = wp.data(),
                 .project_bias = bp.data(), .residual = with_residual ? residual.data() : nullptr,
                 .project_activation = act_p, .out_channels = pc.cout, .y = y.data()});
            ASSERT_EQ(y, want);
          }
        }
      }
  }
}

TEST(ConvExpandDepthwise, RejectsBadArguments) {
  Case c{1, 4, 8, 5, 5, 3, 1, 1};
  ConvGeometry gd = depthwise_of(c);
  std::vector<float> x(4 * 25), we(8 * 4), wd(8 * 9), y(8 * 25);
  kernels::ExpandDepthwiseArgs a{.depthwise = gd, .in_channels = 4, .x = x.data(), .expand_weight = we.data(),
                                 .depthwise_weight = wd.data(), .y = y.data()};
  EXPECT_NO_THROW(kernels::expand_depthwise_forward(a));
  a.in_channels = 0;
  EXPECT_THROW(kernels::expand_depthwise_forward(a), std::invalid_argument);
  a.in_channels = 4;
  a.x = nullptr;
  EXPECT_THROW(kernels::expand_depthwise_forward(a), std::invalid_argument);
  a.x = x.data();
  a.depthwise.groups = 1;  // not depthwise
  EXPECT_THROW(kernels::expand_depthwise_forward(a), std::invalid_argument);
  a.depthwise = gd;
  a.depthwise.kernel_h = 9;  // the kernel does not fit the padded input
  EXPECT_THROW(kernels::expand_depthwise_forward(a), std::invalid_argument);
  a.depthwise = gd;
  a.expand_weight = nullptr;  // no expansion, but 4 input channels for 8
  EXPECT_THROW(kernels::expand_depthwise_forward(a), std::invalid_argument);
  a.expand_weight = we.data();
  std::vector<float> wp(3 * 8), residual(3 * 25);
  a.residual = residual.data();  // a residual without a projection
  EXPECT_THROW(kernels::expand_depthwise_forward(a), std::invalid_argument);
  a.project_weight = wp.data();  // a projection to 0 channels
  EXPECT_THROW(kernels::expand_depthwise_forward(a), std::invalid_argument);
  a.out_channels = 3;
  EXPECT_NO_THROW(kernels::expand_depthwise_forward(a));
}

}  // namespace
}  // namespace omniloc
