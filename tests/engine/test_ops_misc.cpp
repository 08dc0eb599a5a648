// Ops whose checks need no PyTorch: dropout / stochastic-depth statistics and determinism, the shape ops'
// gradients and errors, error messages for bad input, in-place activations, non-contiguous inputs, and the
// BatchNorm fold against the unfolded conv + BN, and the float fast paths of GELU and LayerNorm against double.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "common/test_util.h"
#include "engine/autograd.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/norm_reference.h"
#include "engine/kernels/pointwise.h"
#include "engine/ops.h"
#include "engine/threading.h"
#include "engine/ops/fold_batch_norm.h"
#include "engine/random.h"

namespace omniloc {
namespace {

TEST(Dropout, KeepsAFractionOneMinusPScaledAndIsDeterministic) {
  const int64_t n = 200000;
  const float p = 0.3f;
  Tensor x = Tensor::ones({n});
  Rng r1(11), r2(11);
  const Tensor y = ops::dropout(x, p, true, r1);
  const Tensor y2 = ops::dropout(x, p, true, r2);
  EXPECT_EQ(y.to_vector(), y2.to_vector());  // same seed, same mask
  int64_t kept = 0;
  for (float v : y.to_vector()) {
    if (v != 0.0f) {
      ++kept;
      ASSERT_FLOAT_EQ(v, 1.0f / (1.0f - p));
    }
  }
  // Binomial(n, 0.7): within 5 standard deviations.
  const double sd = std::sqrt(n * p * (1 - p));
  EXPECT_NEAR(static_cast<double>(kept), n * (1 - p), 5 * sd);
  // Eval and p = 0 are the identity; p = 1 zeroes everything.
  Rng r3(1);
  EXPECT_EQ(ops::dropout(x, p, false, r3).to_vector(), x.to_vector());
  EXPECT_EQ(ops::dropout(x, 0.0f, true, r3).to_vector(), x.to_vector());
  EXPECT_EQ(ops::dropout(x, 1.0f, true, r3).to_vector(), std::vector<float>(n, 0.0f));
  EXPECT_THROW(ops::dropout(x, 1.5f, true, r3), std::invalid_argument);
}

TEST(Dropout, GradientIsTheSameMask) {
  Rng rng(4);
  Tensor x = Tensor::uniform({3, 50}, rng, 1.0f, 2.0f).set_requires_grad(true);
  Rng mask_rng(9);
  const Tensor y = ops::dropout(x, 0.5f, true, mask_rng);
  ops::sum(y).backward();
  const auto yv = y.to_vector(), xv = x.to_vector(), gv = x.grad().to_vector();
  for (size_t i = 0; i < yv.size(); ++i) EXPECT_FLOAT_EQ(gv[i], yv[i] / xv[i]);  // d y_i / d x_i = mask_i
}

TEST(StochasticDepth, WholeSamplesSurviveWithProbabilityOneMinusP) {
  const int64_t n = 4000;
  const float p = 0.2f;
  Tensor x = Tensor::ones({n, 3, 2, 2});
  Rng r1(21), r2(21);
  const Tensor y = ops::stochastic_depth(x, p, true, r1);
  EXPECT_EQ(y.to_vector(), ops::stochastic_depth(x, p, true, r2).to_vector());
  const auto v = y.to_vector();
  int64_t survivors = 0;
  for (int64_t s = 0; s < n; ++s) {
    const float first = v[static_cast<size_t>(s * 12)];
    for (int k = 1; k < 12; ++k) ASSERT_EQ(v[static_cast<size_t>(s * 12 + k)], first) << "sample " << s;
    if (first != 0.0f) {
      ++survivors;
      ASSERT_FLOAT_EQ(first, 1.0f / (1.0f - p));
    }
  }
  EXPECT_NEAR(static_cast<double>(survivors), n * (1 - p), 5 * std::sqrt(n * p * (1 - p)));
  Rng r3(1);
  EXPECT_EQ(ops::stochastic_depth(x, p, false, r3).to_vector(), x.to_vector());
  EXPECT_EQ(ops::stochastic_depth(x, 0.0f, true, r3).to_vector(), x.to_vector());
  EXPECT_EQ(ops::stochastic_depth(x, 1.0f, true, r3).to_vector(), std::vector<float>(x.numel(), 0.0f));
  EXPECT_THROW(ops::stochastic_depth(x, -0.1f, true, r3), std::invalid_argument);
}

TEST(ShapeOps, ReshapeFlattenPermuteForwardBackwardAndErrors) {
  Rng rng(3);
  Tensor x = Tensor::uniform({2, 3, 4}, rng, -1, 1).set_requires_grad(true);
  Tensor r = ops::reshape(x, {4, -1});
  EXPECT_EQ(r.shape(), (Shape{4, 6}));
  EXPECT_EQ(r.to_vector(), x.to_vector());
  Tensor f = ops::flatten(x, 1);
  EXPECT_EQ(f.shape(), (Shape{2, 12}));
  EXPECT_EQ(ops::flatten(x, -1).shape(), (Shape{2, 3, 4}));
  Tensor p = ops::permute(x, {2, 0, 1});
  EXPECT_EQ(p.shape(), (Shape{4, 2, 3}));
  EXPECT_EQ(p.at({3, 1, 2}), x.at({1, 2, 3}));
  // d/dx of sum(r * a) + sum(f * b) + sum(p * c) is a + b + c mapped back: check against that directly.
  Tensor a = Tensor::uniform({4, 6}, rng, -1, 1), b = Tensor::uniform({2, 12}, rng, -1, 1),
         c = Tensor::uniform({4, 2, 3}, rng, -1, 1);
  ops::add(ops::add(ops::sum(ops::mul(r, a)), ops::sum(ops::mul(f, b))), ops::sum(ops::mul(p, c))).backward();
  for (int64_t i = 0; i < 2; ++i)
    for (int64_t j = 0; j < 3; ++j)
      for (int64_t k = 0; k < 4; ++k) {
        const int64_t flat = i * 12 + j * 4 + k;
        const float want = a.data()[flat] + b.data()[flat] + c.at({k, i, j});
        // Three O(1) terms accumulated in another order: a couple of ulp of 3, so 1e-6.
        EXPECT_NEAR(x.grad().at({i, j, k}), want, 1e-6);
      }
  EXPECT_THROW(ops::reshape(x, {5, -1}), std::invalid_argument);
  EXPECT_THROW(ops::reshape(x, {-1, -1}), std::invalid_argument);
  EXPECT_THROW(ops::flatten(x, 3), std::invalid_argument);
  EXPECT_THROW(ops::permute(x, {0, 0, 1}), std::invalid_argument);
  EXPECT_THROW(ops::permute(x, {0, 1}), std::invalid_argument);
}

TEST(OpErrors, BadShapesAndTargetsThrowWithContext) {
  Tensor a = Tensor::zeros({2, 3}), b = Tensor::zeros({4});
  try {
    ops::add(a, b);
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("[2, 3]"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ops::mul(a, b), std::invalid_argument);
  Tensor logits = Tensor::zeros({2, 5});
  try {
    ops::cross_entropy(logits, {1, 5});
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("target 5"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ops::cross_entropy(logits, {1}), std::invalid_argument);
  EXPECT_THROW(ops::cross_entropy(logits, {-1, 0}), std::invalid_argument);
  EXPECT_THROW(ops::cross_entropy(Tensor::zeros({5}), {1}), std::invalid_argument);
  Tensor rm = Tensor::zeros({3}), rv = Tensor::ones({3}), w = Tensor::ones({4});
  EXPECT_THROW(ops::batch_norm(Tensor::zeros({2, 3, 2, 2}), w, Tensor(), rm, rv, {}), std::invalid_argument);
  Tensor one_value = Tensor::zeros({1, 3});
  EXPECT_THROW(ops::batch_norm(one_value, Tensor(), Tensor(), rm, rv, {.training = true}), std::invalid_argument);
  EXPECT_THROW(ops::layer_norm_channels(Tensor::zeros({2, 3}), Tensor(), Tensor(), 1e-6f), std::invalid_argument);
  EXPECT_THROW(ops::layer_norm(Tensor::zeros({2, 3}), Tensor::ones({2}), Tensor(), 1e-6f), std::invalid_argument);
}

TEST(Activations, InPlaceMatchesOutOfPlaceAndRefusesTensorsThatNeedGrad) {
  Rng rng(6);
  const Tensor x = Tensor::uniform({3, 37}, rng, -5, 5);
  Tensor a = x.clone();
  ops::hardswish_(a);
  EXPECT_EQ(a.to_vector(), ops::hardswish(x).to_vector());
  Tensor s = x.clone();
  ops::silu_(s);
  EXPECT_EQ(s.to_vector(), ops::silu(x).to_vector());
  Tensor g = x.clone().set_requires_grad(true);
  EXPECT_THROW(ops::relu_(g), std::invalid_argument);
  NoGradGuard no_grad;
  EXPECT_NO_THROW(ops::relu_(g));
}

// add's backward hands its output's gradient to its operands without a copy (accumulate_grad_passed_on):
// the gradients must stay right when that buffer is then doubled in place (z + z), passed on again (y + a),
// and added into (a's second path), and the caller's grad_root must not change.
TEST(Add, GradientPassedOnWithoutACopyStaysRight) {
  Tensor a = Tensor::from_vector({2, 3}, {1, 2, 3, 4, 5, 6}).set_requires_grad(true);
  Tensor b = Tensor::from_vector({2, 3}, {-1, 0, 1, 2, 3, 4}).set_requires_grad(true);
  const std::vector<float> g = {0.5f, -1, 2, 3, -4, 0.25f};
  const Tensor grad_root = Tensor::from_vector({2, 3}, g);
  Tensor y = ops::add(a, b);
  Tensor z = ops::add(y, a);
  Tensor w = ops::add(z, z);  // dw/dz = 2, dz/da = 1 + dy/da = 2, so da = 4 g and db = 2 g
  backward(w, grad_root);
  std::vector<float> four_g, two_g;
  for (float v : g) four_g.push_back(4 * v), two_g.push_back(2 * v);
  EXPECT_EQ(a.grad().to_vector(), four_g);
  EXPECT_EQ(b.grad().to_vector(), two_g);
  EXPECT_EQ(grad_root.to_vector(), g);
}

// add hands one buffer to both operands. Here it reaches three gradients (p's, a's and u's, through two adds);
// a then collects 3g more while u's gradient is still to be read by its own backward: the sum must go to a new
// buffer (a in-place sum would also turn u's gradient into 4g, and v's into 8g).
TEST(Add, SharedGradientIsNotChangedByAnotherOperandsSum) {
  Tensor a = Tensor::from_vector({2, 3}, {1, 2, 3, 4, 5, 6}).set_requires_grad(true);
  Tensor v = Tensor::from_vector({2, 3}, {-1, 0, 1, 2, 3, 4}).set_requires_grad(true);
  const std::vector<float> g = {0.5f, -1, 2, 3, -4, 0.25f};
  Tensor u = ops::scale(v, 2.0f);
  Tensor p = ops::scale(a, 3.0f);
  Tensor y = ops::add(a, u);
  Tensor s = ops::add(y, p);
  backward(s, Tensor::from_vector({2, 3}, g));
  std::vector<float> four_g, two_g;
  for (float x : g) four_g.push_back(4 * x), two_g.push_back(2 * x);
  EXPECT_EQ(a.grad().to_vector(), four_g);
  EXPECT_EQ(v.grad().to_vector(), two_g);
}

TEST(Activations, NonContiguousInputGetsItsGradient) {
  Tensor base = Tensor::from_vector({2, 3}, {-1, 2, -3, 4, -5, 6}).set_requires_grad(true);
  // The transpose as a strided view that shares base's gradient slot through contiguous().
  Tensor t = Tensor::make(base.storage(), 0, {3, 2}, {1, 3});
  t.set_requires_grad(true);
  Tensor y = ops::relu(t);
  EXPECT_EQ(y.to_vector(), (std::vector<float>{0, 4, 2, 0, 0, 6}));
  ops::sum(y).backward();
  EXPECT_EQ(t.grad().to_vector(), (std::vector<float>{0, 1, 1, 0, 0, 1}));
}

TEST(FoldBatchNorm, FoldedConvEqualsConvThenEvalBatchNorm) {
  Rng rng(17);
  const int64_t cin = 3, cout = 5;
  Tensor x = Tensor::uniform({2, cin, 9, 11}, rng, -1, 1);
  Tensor w = Tensor::uniform({cout, cin, 3, 3}, rng, -0.5, 0.5);
  Tensor b = Tensor::uniform({cout}, rng, -0.5, 0.5);
  Tensor gamma = Tensor::uniform({cout}, rng, 0.5, 1.5), beta = Tensor::uniform({cout}, rng, -1, 1);
  Tensor rm = Tensor::uniform({cout}, rng, -1, 1), rv = Tensor::uniform({cout}, rng, 0.2, 2);
  const ops::Conv2dOptions conv{.stride_h = 2, .stride_w = 1, .pad_h = 1, .pad_w = 1};
  const float eps = 1e-3f;
  for (const bool with_bias : {true, false}) {
    const Tensor bias = with_bias ? b : Tensor();
    Tensor unfolded = ops::batch_norm(ops::conv2d(x, w, bias, conv), gamma, beta, rm, rv, {.eps = eps});
    const ops::FoldedConv f = ops::fold_batch_norm(w, bias, gamma, beta, rm, rv, eps);
    Tensor folded = ops::conv2d(x, f.weight, f.bias, conv);
    // Same math in a different order (the scale is applied to the weights before the 27-term sums): a few float
    // roundings on O(1) outputs, 1e-5 of the output scale.
    EXPECT_TRUE(test::close_to_scale(folded, unfolded, 1e-5)) << "with_bias " << with_bias;
  }
  EXPECT_THROW(ops::fold_batch_norm(w, b, Tensor::ones({4}), beta, rm, rv, eps), std::invalid_argument);
}

// The vectorised GELU (piecewise-polynomial normal CDF, pointwise_simd.h) over 4M evenly spaced floats in
// [-10, 10] against x Phi(x) in double (std::erfc). Measured on AVX2 and AVX-512: |y - exact| <= 9.1e-8 |x| (the
// CDF's error plus the rounding of the product), relative error <= 1.7e-7 for x > 0 and <= 2.3e-7 for
// -4 < x < 0 (where the float reference's 1 + erf cancels down to 5e-4); tolerances 1.2e-7 |x|, 2.5e-7 and
// 3e-7. The derivative (same CDF, polynomial exp) within 2e-7 absolute (measured 1.4e-7). The scalar ISA runs the
// std::erf reference, checked elsewhere.
TEST(FastPath, GeluIsAccurateOverADenseSweep) {
  const int64_t n = 4000001;
  std::vector<float> x(n), ones(n, 1.0f);
  for (int64_t i = 0; i < n; ++i) x[i] = -10.0f + 20.0f * static_cast<float>(i) / static_cast<float>(n - 1);
  std::vector<double> exact(n), slope(n);
  for (int64_t i = 0; i < n; ++i) {
    const double xd = x[i], phi = 0.5 * std::erfc(-xd / std::sqrt(2.0));
    exact[i] = xd * phi;
    slope[i] = phi + xd * std::exp(-0.5 * xd * xd) / std::sqrt(2.0 * M_PI);
  }
  for (kernels::Isa isa : kernels::supported_isas()) {
    if (isa == kernels::Isa::Scalar) continue;
    kernels::ScopedIsa scoped(isa);
    std::vector<float> y(n), g(n);
    kernels::unary_forward(kernels::Unary::Gelu, x.data(), y.data(), n);
    kernels::unary_backward(kernels::Unary::Gelu, x.data(), ones.data(), g.data(), n);
    for (int64_t i = 0; i < n; ++i) {
      const double err = std::fabs(y[i] - exact[i]), xd = x[i];
      ASSERT_LE(err, 1.2e-7 * std::fabs(xd)) << kernels::isa_name(isa) << " x=" << xd;
      if (xd > 0) {
        ASSERT_LE(err, 2.5e-7 * exact[i]) << kernels::isa_name(isa) << " x=" << xd;
      }
      if (xd < 0 && xd > -4) {
        ASSERT_LE(err, 3e-7 * std::fabs(exact[i])) << kernels::isa_name(isa) << " x=" << xd;
      }
      ASSERT_LE(std::fabs(g[i] - slope[i]), 2e-7) << kernels::isa_name(isa) << " grad x=" << xd;
    }
    // Far tails and non-finite inputs: 0 below -6 (as the float reference), x above 6, NaN stays NaN.
    const float special[] = {-7.0f, -1e30f, 7.0f, 1e30f, std::numeric_limits<float>::infinity(),
                             std::numeric_limits<float>::quiet_NaN(), 0.0f};
    float out[7];
    kernels::unary_forward(kernels::Unary::Gelu, special, out, 7);
    EXPECT_EQ(out[0], 0.0f);
    EXPECT_EQ(out[1], 0.0f);
    EXPECT_EQ(out[2], 7.0f);
    EXPECT_EQ(out[3], 1e30f);
    EXPECT_EQ(out[4], std::numeric_limits<float>::infinity());
    EXPECT_TRUE(std::isnan(out[5]));
    EXPECT_EQ(out[6], 0.0f);
  }
}

// LayerNorm over channels in float (the corrected two-pass algorithm, vectorised across positions) against the
// double reference, on x = 5 + 2 N(0, 1), so a plain one-pass or uncorrected float mean would show. Rounding
// errors of C terms add like a random walk, ~sqrt(C) eps = 2.3e-6 at C = 1536 (the worst case C eps / 2 is
// 4.6e-5). Measured up to C = 1536: mean within 6e-8 relative, invstd 7.5e-7 relative, y 6e-7 of its scale.
// Tolerances: mean 1e-6 (|mean| + std), invstd 3e-6 relative, y 3e-6 of max(1, max |y|). Shapes: rows shorter
// than, equal to and longer than a vector (the overlapping last vector), N = 2, ConvNeXt's C = 192 and 1536.
TEST(FastPath, LayerNormChannelsFloatMatchesDoubleReference) {
  Rng rng(41);
  struct Shape3 {
    int64_t outer, channels, inner;
  };
  for (const Shape3 sh : {Shape3{2, 5, 21}, Shape3{1, 192, 300}, Shape3{1, 768, 67}, Shape3{2, 33, 16},
                          Shape3{1, 1536, 64}, Shape3{1, 3, 7}, Shape3{3, 17, 8}}) {
    const kernels::NormShape s{sh.outer, sh.channels, sh.inner};
    const int64_t n = sh.outer * sh.channels * sh.inner, positions = sh.outer * sh.inner;
    std::vector<float> x(n), w(sh.channels), b(sh.channels);
    for (float& v : x) v = 5.0f + 2.0f * rng.normal();
    for (float& v : w) v = rng.uniform(0.5f, 1.5f);
    for (float& v : b) v = rng.uniform(-1.0f, 1.0f);
    std::vector<double> xd(x.begin(), x.end()), wd(w.begin(), w.end()), bd(b.begin(), b.end());
    std::vector<double> yd(n), md(positions), rd(positions);
    kernels::layer_norm_reference<double>(s, xd.data(), wd.data(), bd.data(), 1e-6, yd.data(), md.data(), rd.data());
    double scale = 1.0;
    for (double v : yd) scale = std::max(scale, std::fabs(v));
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      std::vector<float> y(n), m(positions), r(positions);
      for (int64_t o = 0; o < sh.outer; ++o)
        kernels::layer_norm_tile_forward_float(s, x.data(), w.data(), b.data(), 1e-6f, o, 0, sh.inner, y.data(),
                                               m.data(), r.data());
      const std::string where = std::string(kernels::isa_name(isa)) + " " + std::to_string(sh.outer) + "x" +
                                std::to_string(sh.channels) + "x" + std::to_string(sh.inner);
      for (int64_t i = 0; i < positions; ++i) {
        ASSERT_LE(std::fabs(m[i] - md[i]), 1e-6 * (std::fabs(md[i]) + 1.0 / rd[i])) << where << " mean " << i;
        ASSERT_LE(std::fabs(r[i] - rd[i]), 3e-6 * rd[i]) << where << " invstd " << i;
      }
      for (int64_t i = 0; i < n; ++i) ASSERT_LE(std::fabs(y[i] - yd[i]), 3e-6 * scale) << where << " y " << i;
    }
    // Through the op (tiles, threads: on two threads a single row's positions are split into tiles), when the
    // shape is NCHW-like.
    for (int threads : {1, 2}) {
      ScopedNumThreads scoped_threads(threads);
      const Tensor y_op = ops::layer_norm_channels(Tensor::from_vector({sh.outer, sh.channels, 1, sh.inner}, x),
                                                   Tensor::from_vector({sh.channels}, w),
                                                   Tensor::from_vector({sh.channels}, b), 1e-6f);
      const std::vector<float> yv = y_op.to_vector();
      for (int64_t i = 0; i < n; ++i)
        ASSERT_LE(std::fabs(yv[i] - yd[i]), 3e-6 * scale) << "op, y " << i << ", " << threads << " threads";
    }
  }
}

// BatchNorm in training mode through the op (blocked float sums, block sums in double; engine/ops/batch_norm.cpp)
// against the double reference, forward and backward, on x = 5 + 2 N(0, 1) (a mean far from 0, as after a conv
// with a bias; an unshifted float sum would show) and planes shorter than, equal to and longer than a block of
// 256. Each float block sum of <= 256 terms errs by ~sqrt(256) 2^-24 of its scale (1e-6), so: mean / invstd
// (seen through y) and y 1e-5 of max(1, max |y|); gw, gb 1e-5 of max(1, max |.|) (sums of up to 16 x 300
// O(1) terms); gx 1e-5 of its scale (the three-term cancellation, as the torch test's 2e-5 absolute).
// ops::batch_norm with the ReLU fused against ops::relu of the plain op (and ops::batch_norm_add_relu against
// relu(add(plain op, residual))), train and eval, on every ISA: the same output and running statistics bit for
// bit, and the same gradients (the same mask, from the forward's own arithmetic, and the same row kernels summing
// the same terms), up to the sign of zeros.
TEST(FastPath, BatchNormReluEqualsReluOfBatchNorm) {
  Rng rng(44);
  for (const Shape& shape : {Shape{4, 5, 6, 7}, Shape{2, 3, 3, 100}, Shape{8, 3}}) {
    const int64_t C = shape[1];
    const Tensor x = Tensor::uniform(shape, rng, -1.5f, 2.5f), gy = Tensor::uniform(shape, rng, -1.0f, 1.0f);
    const Tensor residual = Tensor::uniform(shape, rng, -1.0f, 1.0f);
    const Tensor w = Tensor::uniform({C}, rng, 0.5f, 1.5f), b = Tensor::uniform({C}, rng, -1.0f, 1.0f);
    for (const bool training : {true, false})
      for (kernels::Isa isa : kernels::supported_isas()) {
        kernels::ScopedIsa scoped(isa);
        const std::string where = shape_to_string(shape) + (training ? " train " : " eval ") + kernels::isa_name(isa);
        struct Run {
          Tensor x, w, b, r, rm, rv, y;
        };
        // with_residual: ops::batch_norm_add_relu against relu(add(batch_norm, r)).
        auto run = [&](bool fused, bool with_residual) {
          Run r{x.clone().set_requires_grad(true), w.clone().set_requires_grad(true),
                b.clone().set_requires_grad(true), residual.clone().set_requires_grad(true),
                Tensor::full({C}, 0.2f), Tensor::full({C}, 1.5f), Tensor()};
          const ops::BatchNormOptions o{.training = training, .relu = fused && !with_residual};
          if (with_residual)
            r.y = fused ? ops::batch_norm_add_relu(r.x, r.w, r.b, r.rm, r.rv, r.r, o)
                        : ops::relu(ops::add(ops::batch_norm(r.x, r.w, r.b, r.rm, r.rv, o), r.r));
          else
            r.y = fused ? ops::batch_norm(r.x, r.w, r.b, r.rm, r.rv, o)
                        : ops::relu(ops::batch_norm(r.x, r.w, r.b, r.rm, r.rv, o));
          backward(r.y, gy);
          return r;
        };
        for (const bool with_residual : {false, true}) {
          const std::string what = where + (with_residual ? " + residual" : "");
          const Run fused = run(true, with_residual), plain = run(false, with_residual);
          EXPECT_EQ(fused.y.to_vector(), plain.y.to_vector()) << what;
          EXPECT_EQ(fused.rm.to_vector(), plain.rm.to_vector()) << what;
          EXPECT_EQ(fused.rv.to_vector(), plain.rv.to_vector()) << what;
          EXPECT_EQ(fused.x.grad().to_vector(), plain.x.grad().to_vector()) << what;
          EXPECT_EQ(fused.w.grad().to_vector(), plain.w.grad().to_vector()) << what;
          EXPECT_EQ(fused.b.grad().to_vector(), plain.b.grad().to_vector()) << what;
          if (with_residual) {
            EXPECT_EQ(fused.r.grad().to_vector(), plain.r.grad().to_vector()) << what;
          }
          int64_t zeros = 0;
          for (float v : fused.y.to_vector()) zeros += v == 0.0f;
          EXPECT_GT(zeros, 0) << what << ": the ReLU never cut";
        }
      }
  }
}

TEST(FastPath, BatchNormTrainingMatchesDoubleReference) {
  Rng rng(43);
  // x = mean + std N(0, 1): the last two shapes with a mean 100 std from 0 (statistics summed about 0 would lose
  // ~13 bits of the variance to cancellation; the running variance checks it).
  struct Shape3 {
    int64_t outer, channels, inner;
    float mean = 5.0f, std = 2.0f;
  };
  for (const Shape3 sh : {Shape3{2, 5, 21}, Shape3{4, 3, 256}, Shape3{3, 7, 300}, Shape3{16, 2, 1},
                          Shape3{2, 40, 64}, Shape3{4, 3, 320, 100.0f, 1.0f}, Shape3{16, 3, 1, 100.0f, 1.0f}}) {
    const kernels::NormShape s{sh.outer, sh.channels, sh.inner};
    const int64_t n = sh.outer * sh.channels * sh.inner;
    std::vector<float> x(n), gy(n), w(sh.channels), b(sh.channels);
    for (float& v : x) v = sh.mean + sh.std * rng.normal();
    for (float& v : gy) v = rng.normal();
    for (float& v : w) v = rng.uniform(0.5f, 1.5f);
    for (float& v : b) v = rng.uniform(-1.0f, 1.0f);
    std::vector<double> xd(x.begin(), x.end()), gyd(gy.begin(), gy.end()), wd(w.begin(), w.end()),
        bd(b.begin(), b.end());
    const auto ref = kernels::batch_norm_reference<double>(s, xd.data(), wd.data(), bd.data(), 1e-5);
    std::vector<double> gxd(n), gwd(sh.channels), gbd(sh.channels);
    kernels::batch_norm_backward_reference<double>(s, xd.data(), wd.data(), ref.mean.data(), ref.invstd.data(), true,
                                                   gyd.data(), gxd.data(), gwd.data(), gbd.data());
    const Shape shape{sh.outer, sh.channels, 1, sh.inner};
    Tensor xt = Tensor::from_vector(shape, x).set_requires_grad(true);
    Tensor wt = Tensor::from_vector({sh.channels}, w).set_requires_grad(true);
    Tensor bt = Tensor::from_vector({sh.channels}, b).set_requires_grad(true);
    Tensor rm = Tensor::zeros({sh.channels}), rv = Tensor::ones({sh.channels});
    const Tensor y = ops::batch_norm(xt, wt, bt, rm, rv, {.training = true});
    backward(y, Tensor::from_vector(shape, gy));
    const std::string where =
        std::to_string(sh.outer) + "x" + std::to_string(sh.channels) + "x" + std::to_string(sh.inner);
    auto check = [&](const std::vector<float>& got, const std::vector<double>& want, const char* what) {
      double scale = 1.0;
      for (double v : want) scale = std::max(scale, std::fabs(v));
      ASSERT_EQ(got.size(), want.size()) << where << " " << what;
      for (size_t i = 0; i < got.size(); ++i)
        ASSERT_LE(std::fabs(got[i] - want[i]), 1e-5 * scale) << where << " " << what << " " << i;
    };
    check(y.to_vector(), ref.y, "y");
    check(xt.grad().to_vector(), gxd, "gx");
    check(wt.grad().to_vector(), gwd, "gw");
    check(bt.grad().to_vector(), gbd, "gb");
    check(rm.to_vector(), [&] {  // momentum 0.1 from 0: a tenth of the batch mean
      std::vector<double> m(ref.mean);
      for (double& v : m) v *= 0.1;
      return m;
    }(), "running_mean");
    check(rv.to_vector(), [&] {  // 0.9 x 1 + 0.1 x the unbiased batch variance
      const double count = static_cast<double>(sh.outer * sh.inner);
      std::vector<double> v(ref.invstd);
      for (double& u : v) u = 0.9 + 0.1 * (1.0 / (u * u) - 1e-5) * count / (count - 1.0);
      return v;
    }(), "running_var");
  }
}

}  // namespace
}  // namespace omniloc
