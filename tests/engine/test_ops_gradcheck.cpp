// Gradient checks of every op's scalar reference, in double, by central differences; and the SIMD fast paths
// against the reference for every ISA this CPU runs. No PyTorch here (test_ops_torch.cpp compares with it).
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/norm_reference.h"
#include "engine/kernels/pointwise.h"
#include "engine/kernels/softmax_reference.h"
#include "engine/random.h"

namespace omniloc {
namespace {

using Vec = std::vector<double>;

// The one gradient-check rule: central differences with step 1e-6 in double have truncation error ~h^2 f'''
// (~1e-12 here) and round-off ~1e-16 / h (~1e-10), so |analytic - numeric| <= 1e-7 + 1e-6 |numeric| leaves
// three orders of margin while still catching any wrong term (those are O(1e-2) or more).
constexpr double kStep = 1e-6, kAtol = 1e-7, kRtol = 1e-6;

// Checks vjp(x, gy) against d(gy . f(x)) / dx for a random gy.
::testing::AssertionResult grad_check(const std::function<Vec(const Vec&)>& f,
                                      const std::function<Vec(const Vec&, const Vec&)>& vjp, const Vec& x,
                                      uint64_t seed = 1) {
  Rng rng(seed);
  const Vec y = f(x);
  Vec gy(y.size());
  for (double& g : gy) g = rng.uniform(-1.0f, 1.0f);
  const Vec analytic = vjp(x, gy);
  if (analytic.size() != x.size()) return ::testing::AssertionFailure() << "vjp size " << analytic.size();
  for (size_t i = 0; i < x.size(); ++i) {
    Vec xp = x, xm = x;
    xp[i] += kStep;
    xm[i] -= kStep;
    const Vec yp = f(xp), ym = f(xm);
    double numeric = 0;
    for (size_t j = 0; j < y.size(); ++j) numeric += gy[j] * (yp[j] - ym[j]) / (2 * kStep);
    if (!(std::fabs(analytic[i] - numeric) <= kAtol + kRtol * std::fabs(numeric)))
      return ::testing::AssertionFailure() << "element " << i << ": analytic " << analytic[i] << " vs numeric "
                                           << numeric;
  }
  return ::testing::AssertionSuccess();
}

Vec random_vec(size_t n, uint64_t seed, double lo = -2, double hi = 2) {
  Rng rng(seed);
  Vec v(n);
  for (double& x : v) x = lo + (hi - lo) * rng.uniform01();
  return v;
}

// Keeps values at least `gap` away from every kink of the activations (0, 6, -3, 3) so differences are smooth.
Vec away_from_kinks(Vec v, double gap = 0.05) {
  for (double& x : v)
    for (double k : {0.0, 6.0, -3.0, 3.0})
      if (std::fabs(x - k) < gap) x = k + (x < k ? -gap : gap);
  return v;
}

const kernels::Unary kAllUnary[] = {kernels::Unary::Relu,    kernels::Unary::Relu6,   kernels::Unary::Hardswish,
                                    kernels::Unary::Hardsigmoid, kernels::Unary::Silu, kernels::Unary::Sigmoid,
                                    kernels::Unary::Gelu};

TEST(GradCheck, ActivationsInDouble) {
  const Vec x = away_from_kinks(random_vec(41, 3, -8, 8));
  for (kernels::Unary op : kAllUnary) {
    auto f = [op](const Vec& v) {
      Vec y(v.size());
      kernels::unary_forward_reference(op, v.data(), y.data(), static_cast<int64_t>(v.size()));
      return y;
    };
    auto vjp = [op](const Vec& v, const Vec& gy) {
      Vec gx(v.size());
      kernels::unary_backward_reference(op, v.data(), gy.data(), gx.data(), static_cast<int64_t>(v.size()));
      return gx;
    };
    EXPECT_TRUE(grad_check(f, vjp, x)) << kernels::unary_name(op);
  }
}

TEST(GradCheck, ActivationKinksFollowPyTorch) {
  using kernels::Unary;
  EXPECT_EQ(kernels::unary_derivative_reference(Unary::Relu, 0.0), 0.0);
  // PyTorch 1.13's hardswish_backward uses x/3 + 0.5 on [-3, 3) (test_ops_torch.cpp checks it against torch).
  EXPECT_EQ(kernels::unary_derivative_reference(Unary::Hardswish, -3.0), -0.5);
  EXPECT_EQ(kernels::unary_derivative_reference(Unary::Hardswish, 3.0), 1.0);
  EXPECT_EQ(kernels::unary_derivative_reference(Unary::Hardsigmoid, -3.0), 0.0);
  EXPECT_EQ(kernels::unary_derivative_reference(Unary::Hardsigmoid, 3.0), 0.0);
  EXPECT_EQ(kernels::unary_derivative_reference(Unary::Hardsigmoid, 2.999), 1.0 / 6.0);
}

// x packs (x, w, b) of a norm: the checks differentiate with respect to all three at once.
struct NormCase {
  kernels::NormShape s;
  size_t nx() const { return static_cast<size_t>(s.outer * s.channels * s.inner); }
  size_t nc() const { return static_cast<size_t>(s.channels); }
};

TEST(GradCheck, BatchNormTrainingThroughBatchStatistics) {
  for (const NormCase c : {NormCase{{3, 5, 7}}, NormCase{{6, 3, 1}}, NormCase{{1, 2, 9}}}) {
    const size_t nx = c.nx(), nc = c.nc();
    auto f = [&](const Vec& p) {
      return kernels::batch_norm_reference<double>(c.s, p.data(), p.data() + nx, p.data() + nx + nc, 1e-5).y;
    };
    auto vjp = [&](const Vec& p, const Vec& gy) {
      auto r = kernels::batch_norm_reference<double>(c.s, p.data(), p.data() + nx, p.data() + nx + nc, 1e-5);
      Vec g(p.size());
      kernels::batch_norm_backward_reference<double>(c.s, p.data(), p.data() + nx, r.mean.data(), r.invstd.data(),
                                                     true, gy.data(), g.data(), g.data() + nx, g.data() + nx + nc);
      return g;
    };
    EXPECT_TRUE(grad_check(f, vjp, random_vec(nx + 2 * nc, 11)));
  }
}

TEST(GradCheck, BatchNormEvalWithRunningStatistics) {
  const NormCase c{{2, 4, 5}};
  const size_t nx = c.nx(), nc = c.nc();
  const Vec rm = random_vec(nc, 5), rv = random_vec(nc, 6, 0.5, 2.0);
  auto f = [&](const Vec& p) {
    return kernels::batch_norm_reference<double>(c.s, p.data(), p.data() + nx, p.data() + nx + nc, 1e-3, rm.data(),
                                                 rv.data())
        .y;
  };
  auto vjp = [&](const Vec& p, const Vec& gy) {
    auto r = kernels::batch_norm_reference<double>(c.s, p.data(), p.data() + nx, p.data() + nx + nc, 1e-3, rm.data(),
                                                   rv.data());
    Vec g(p.size());
    kernels::batch_norm_backward_reference<double>(c.s, p.data(), p.data() + nx, r.mean.data(), r.invstd.data(),
                                                   false, gy.data(), g.data(), g.data() + nx, g.data() + nx + nc);
    return g;
  };
  EXPECT_TRUE(grad_check(f, vjp, random_vec(nx + 2 * nc, 12)));
}

TEST(GradCheck, LayerNormOverChannelsAndOverLastDim) {
  // [N, C, HW] as ConvNeXt's LayerNorm2d, [rows, C, 1] as nn.LayerNorm, and N = 1.
  for (const NormCase c : {NormCase{{2, 5, 6}}, NormCase{{7, 9, 1}}, NormCase{{1, 3, 4}}}) {
    const size_t nx = c.nx(), nc = c.nc(), np = static_cast<size_t>(c.s.outer * c.s.inner);
    auto f = [&](const Vec& p) {
      Vec y(nx), m(np), r(np);
      kernels::layer_norm_reference<double>(c.s, p.data(), p.data() + nx, p.data() + nx + nc, 1e-6, y.data(),
                                            m.data(), r.data());
      return y;
    };
    auto vjp = [&](const Vec& p, const Vec& gy) {
      Vec y(nx), m(np), r(np), g(p.size());
      kernels::layer_norm_reference<double>(c.s, p.data(), p.data() + nx, p.data() + nx + nc, 1e-6, y.data(),
                                            m.data(), r.data());
      kernels::layer_norm_backward_reference<double>(c.s, p.data(), p.data() + nx, m.data(), r.data(), gy.data(),
                                                     g.data(), g.data() + nx, g.data() + nx + nc);
      return g;
    };
    EXPECT_TRUE(grad_check(f, vjp, random_vec(nx + 2 * nc, 13)));
  }
}

TEST(GradCheck, SoftmaxLogSoftmaxCrossEntropy) {
  const int64_t rows = 3, n = 7;
  const Vec x = random_vec(static_cast<size_t>(rows * n), 21, -4, 4);
  auto rowwise = [&](auto fn) {
    return [=](const Vec& v) {
      Vec y(v.size());
      for (int64_t r = 0; r < rows; ++r) fn(v.data() + r * n, n, y.data() + r * n);
      return y;
    };
  };
  auto sm = rowwise(kernels::softmax_row<double, double>);
  auto lsm = rowwise(kernels::log_softmax_row<double, double>);
  EXPECT_TRUE(grad_check(sm, [&](const Vec& v, const Vec& gy) {
    const Vec y = sm(v);
    Vec gx(v.size());
    for (int64_t r = 0; r < rows; ++r) kernels::softmax_row_backward<double>(y.data() + r * n, gy.data() + r * n, n, gx.data() + r * n);
    return gx;
  }, x));
  EXPECT_TRUE(grad_check(lsm, [&](const Vec& v, const Vec& gy) {
    const Vec y = lsm(v);
    Vec gx(v.size());
    for (int64_t r = 0; r < rows; ++r)
      kernels::log_softmax_row_backward<double>(y.data() + r * n, gy.data() + r * n, n, gx.data() + r * n);
    return gx;
  }, x));
  const std::vector<int64_t> targets{4, 0, 6};
  auto ce = [&](const Vec& v) {
    Vec prob(v.size());
    return Vec{kernels::cross_entropy_reference<double>(v.data(), targets.data(), rows, n, prob.data())};
  };
  EXPECT_TRUE(grad_check(ce, [&](const Vec& v, const Vec& gy) {
    Vec prob(v.size()), gx(v.size());
    kernels::cross_entropy_reference<double>(v.data(), targets.data(), rows, n, prob.data());
    kernels::cross_entropy_backward_reference<double>(prob.data(), targets.data(), rows, n, gy[0], gx.data());
    return gx;
  }, x));
}

// ---- fast paths vs the reference, every ISA -------------------------------------------------------------

std::vector<float> test_inputs(int64_t n) {
  Rng rng(99);
  std::vector<float> v(static_cast<size_t>(n));
  for (float& x : v) x = rng.uniform(-9.0f, 9.0f);
  // The kinks themselves, exactly, and extremes for the exp-based ones.
  const float special[] = {0.0f, -0.0f, 3.0f, -3.0f, 6.0f, -6.0f, 100.0f, -100.0f, 87.0f, -87.0f, 1e-8f, -1e-8f};
  for (size_t i = 0; i < std::size(special) && i * 7 < v.size(); ++i) v[i * 7] = special[i];
  return v;
}

TEST(FastPath, ActivationsMatchTheReferenceOnEveryIsa) {
  // Sizes: below one vector, not a multiple of 16, and big enough to be split across threads.
  for (int64_t n : {5, 1013, 70001}) {
    const auto x = test_inputs(n);
    const auto gy = test_inputs(n);
    for (kernels::Unary op : kAllUnary) {
      std::vector<float> y_ref(x.size()), g_ref(x.size());
      kernels::unary_forward_reference(op, x.data(), y_ref.data(), n);
      kernels::unary_backward_reference(op, x.data(), gy.data(), g_ref.data(), n);
      for (kernels::Isa isa : kernels::supported_isas()) {
        kernels::ScopedIsa scoped(isa);
        std::vector<float> y(x.size()), g(x.size());
        kernels::unary_forward(op, x.data(), y.data(), n);
        kernels::unary_backward(op, x.data(), gy.data(), g.data(), n);
        // Piecewise-linear ones are computed operation for operation like the reference: exact. The exp-based
        // ones use a polynomial exp good to a few ulp: 4e-7 relative plus 1e-30 absolute for underflowed tails.
        const bool exact = op == kernels::Unary::Relu || op == kernels::Unary::Relu6 ||
                           op == kernels::Unary::Hardswish || op == kernels::Unary::Hardsigmoid;
        const bool gelu = op == kernels::Unary::Gelu;
        for (int64_t i = 0; i < n; ++i) {
          // GELU: the SIMD erfc is good to ~6e-7 relative, and the float reference itself loses ~6e-8 |x| to
          // the cancellation in 1 + erf on the negative side: 1.5e-6 relative + 1e-7 |x| absolute.
          const double tol_y = exact ? 0.0
                               : gelu ? 1.5e-6 * std::fabs(y_ref[i]) + 1e-7 * std::fabs(x[i])
                                      : 1e-30 + 4e-7 * std::fabs(y_ref[i]);
          // silu' = s (1 + x (1 - s)) cancels near x = -1.28, so its error scales with |gy| (1 + |x|), not |g|.
          // GELU' = Phi + x phi also cancels (near x = -0.75): its error scales with |gy| (1 + |x|) too.
          const double tol_g = exact ? 0.0
                               : 1e-30 + (gelu ? 1.5e-6 : 4e-7) * std::fabs(g_ref[i]) +
                                     (gelu ? 1e-6 : 4e-7) * std::fabs(gy[i]) * (1 + std::fabs(x[i]));
          ASSERT_LE(std::fabs(double(y[i]) - y_ref[i]), tol_y)
              << kernels::unary_name(op) << " " << kernels::isa_name(isa) << " x=" << x[i];
          ASSERT_LE(std::fabs(double(g[i]) - g_ref[i]), tol_g)
              << kernels::unary_name(op) << " grad " << kernels::isa_name(isa) << " x=" << x[i];
        }
      }
    }
  }
}

TEST(FastPath, AddMulAffineMatchTheReference) {
  for (int64_t n : {3, 100, 70001}) {
    const auto a = test_inputs(n);
    const std::vector<float> bb(a.rbegin(), a.rend());
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      std::vector<float> s(a.size()), p(a.size());
      kernels::add_same_shape(a.data(), bb.data(), s.data(), n);
      kernels::mul_same_shape(a.data(), bb.data(), p.data(), n);
      for (int64_t i = 0; i < n; ++i) {
        ASSERT_EQ(s[i], a[i] + bb[i]) << kernels::isa_name(isa);
        ASSERT_EQ(p[i], a[i] * bb[i]) << kernels::isa_name(isa);
      }
    }
  }
  for (const kernels::ChannelAffineShape shape :
       {kernels::ChannelAffineShape{2, 3, 37, false}, kernels::ChannelAffineShape{3, 5, 1, true},
        kernels::ChannelAffineShape{4, 64, 333, false}}) {
    const int64_t n = shape.outer * shape.channels * shape.inner;
    const int64_t k = shape.per_outer ? shape.outer * shape.channels : shape.channels;
    const auto x = test_inputs(n);
    const auto sc = test_inputs(k + 7), sh = test_inputs(k + 13);
    std::vector<float> ref(x.size());
    kernels::channel_affine_reference(shape, x.data(), sc.data() + 7, sh.data() + 13, ref.data());
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      std::vector<float> y(x.size());
      kernels::channel_affine(shape, x.data(), sc.data() + 7, sh.data() + 13, y.data());
      // The SIMD paths fuse the multiply-add: one rounding instead of two, so they may differ by the product's
      // rounding (2^-24 |x a|) plus the result's (2^-24 |y|, doubled for the tie cases).
      for (int64_t i = 0; i < n; ++i) {
        const int64_t o = i / (shape.channels * shape.inner), c = (i / shape.inner) % shape.channels;
        const float a = sc[7 + (shape.per_outer ? o * shape.channels + c : c)];
        ASSERT_LE(std::fabs(double(y[i]) - ref[i]), std::ldexp(std::fabs(double(x[i]) * a), -24) + std::ldexp(std::fabs(ref[i]), -23))
            << kernels::isa_name(isa) << " at " << i;
      }
    }
  }
}

// A training BatchNorm's backward row passes (kernels::batch_norm_row_*) on every ISA. The ReLU mask is the
// forward's own: apply with kf = 1, bf = cf = 0 returns gy exactly where channel_affine's ReLU kept y > 0 and 0
// elsewhere, bit for bit, also for x on and next to the kink (x a + b = 0). The sums are within the float
// blocks' rounding of the reference's (both sum blocks of 256 terms in float, in different orders: 256 x 2^-24 of
// the summed magnitudes, doubled), apply within two roundings of each of its three terms.
TEST(FastPath, BatchNormRowPassesMatchTheReferenceAndTheForwardsMask) {
  Rng rng(7);
  const float a = 0.75f, b = -0.3f, mf = 0.1f, kf = 1.3f, bf = -0.2f, cf = 0.05f;
  for (int64_t n : {1, 15, 16, 17, 100, 256, 257, 1000}) {
    std::vector<float> x(n), gy(n);
    for (int64_t i = 0; i < n; ++i) x[i] = rng.normal(), gy[i] = rng.normal();
    // At the kink one rounding (the vector FMA) and two (the scalar reference) may disagree on the sign of y, so
    // those inputs go to the mask check only, which compares each path with the forward on the same ISA.
    std::vector<float> x_kink = x;
    if (n > 8) {
      const float kink = -b / a;
      x_kink[3] = kink, x_kink[5] = std::nextafter(kink, 1.0f), x_kink[7] = std::nextafter(kink, -1.0f);
    }
    for (const bool relu : {false, true}) {
      const kernels::BatchNormRowMask mask{relu, a, b};
      double ref_g, ref_x, mag_g = 0, mag_x = 0, mag_apply = 0;
      kernels::batch_norm_row_sums_reference(x.data(), gy.data(), n, mf, mask, &ref_g, &ref_x);
      std::vector<float> ref_apply(n);
      kernels::batch_norm_row_apply_reference(x.data(), gy.data(), n, mf, mask, kf, bf, cf, ref_apply.data());
      for (int64_t i = 0; i < n; ++i) {
        mag_g += std::fabs(gy[i]), mag_x += std::fabs(double(gy[i]) * (x[i] - mf));
        mag_apply = std::max<double>(mag_apply, std::fabs(kf * gy[i]) + std::fabs(bf * (x[i] - mf)) + std::fabs(cf));
      }
      for (kernels::Isa isa : kernels::supported_isas()) {
        kernels::ScopedIsa scoped(isa);
        const std::string where = std::string(kernels::isa_name(isa)) + " n " + std::to_string(n) +
                                  (relu ? " relu" : "");
        double g, gx;
        kernels::batch_norm_row_sums(x.data(), gy.data(), n, mf, mask, &g, &gx);
        EXPECT_NEAR(g, ref_g, std::ldexp(mag_g, -15)) << where;
        EXPECT_NEAR(gx, ref_x, std::ldexp(mag_x, -15)) << where;
        std::vector<float> out(n), y(n);
        kernels::batch_norm_row_apply(x.data(), gy.data(), n, mf, mask, kf, bf, cf, out.data());
        for (int64_t i = 0; i < n; ++i)
          ASSERT_NEAR(out[i], ref_apply[i], std::ldexp(mag_apply, -22)) << where << " at " << i;
        kernels::channel_affine({1, 1, n, false, true}, x_kink.data(), &a, &b, y.data());
        kernels::batch_norm_row_apply(x_kink.data(), gy.data(), n, mf, mask, 1.0f, 0.0f, 0.0f, out.data());
        for (int64_t i = 0; i < n; ++i)
          ASSERT_EQ(out[i], !relu || y[i] > 0.0f ? gy[i] : 0.0f) << where << " mask at " << i << " y " << y[i];
        if (!relu) continue;
        // relu(x a + b + r): channel_affine_add_relu's mask, and the masked gy the sums pass stores.
        std::vector<float> r(n), masked(n, -7.0f);
        for (int64_t i = 0; i < n; ++i) r[i] = 0.5f * gy[(i * 7) % n];
        if (n > 8) r[3] = 0.0f, r[5] = 0.0f, r[7] = 0.0f;  // the kink elements stay on the kink
        kernels::channel_affine_add_relu({1, 1, n, false, false}, x_kink.data(), &a, &b, r.data(), y.data());
        const kernels::BatchNormRowMask with_residual{true, a, b, r.data(), masked.data()};
        kernels::batch_norm_row_sums(x_kink.data(), gy.data(), n, mf, with_residual, &g, &gx);
        kernels::batch_norm_row_apply(x_kink.data(), gy.data(), n, mf, with_residual, 1.0f, 0.0f, 0.0f, out.data());
        for (int64_t i = 0; i < n; ++i) {
          ASSERT_EQ(out[i], y[i] > 0.0f ? gy[i] : 0.0f) << where << " residual mask at " << i << " y " << y[i];
          ASSERT_EQ(masked[i], out[i]) << where << " stored at " << i;
        }
      }
    }
  }
}

}  // namespace
}  // namespace omniloc
