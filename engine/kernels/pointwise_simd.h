// The element-wise kernels written once against a thin vector wrapper V (pointwise_avx2.cpp and
// pointwise_avx512.cpp each define one and instantiate these templates). Every template here depends on V, so
// the AVX2 and AVX-512 instantiations are distinct symbols and the linker can never mix them up; nothing in
// this header is a non-template inline function for the same reason.
//
// V provides: kWidth, load, store, set1, add, sub, mul, div, fmadd (a*b+c), max, min, sqrt, exp,
// select_{gt,lt,le}(a, b, t, f) = (a op b) ? t : f lane-wise, to_int (truncating) / to_float between float and
// 32-bit integer lanes, and lookup16(table, i) = table[i & 15] lane-wise.
//
// The bodies mirror unary_reference() in pointwise.h operation for operation (same divisions, same
// comparisons), so relu/relu6/hardswish/hardsigmoid match the reference bit for bit; sigmoid and silu differ
// only by the polynomial exp (a few ulp), GELU by the piecewise-polynomial normal CDF (~1e-7 |x|).
#pragma once

#include <algorithm>
#include <cstdint>

#include "engine/kernels/pointwise.h"

namespace omniloc::kernels::simd {

// Cephes-style exp: x = n ln2 + r, |r| <= ln2/2, degree-6 polynomial for e^r, times 2^n via the exponent.
// Relative error about 2 ulp over the clamped range [-87.3, 88.4].
template <class V>
typename V::type exp_poly(typename V::type x) {
  using T = typename V::type;
  x = V::min(V::max(x, V::set1(-87.3365447505f)), V::set1(88.3762626647949f));
  const T n = V::round(V::mul(x, V::set1(1.44269504088896341f)));
  T r = V::fmadd(n, V::set1(-0.693359375f), x);
  r = V::fmadd(n, V::set1(2.12194440e-4f), r);
  T p = V::set1(1.9875691500E-4f);
  p = V::fmadd(p, r, V::set1(1.3981999507E-3f));
  p = V::fmadd(p, r, V::set1(8.3334519073E-3f));
  p = V::fmadd(p, r, V::set1(4.1665795894E-2f));
  p = V::fmadd(p, r, V::set1(1.6666665459E-1f));
  p = V::fmadd(p, r, V::set1(5.0000001201E-1f));
  p = V::fmadd(p, V::mul(r, r), V::add(r, V::set1(1.0f)));
  return V::mul(p, V::pow2i(n));
}

// The standard normal CDF Phi(x) for GELU (the exact, erf form), from its tail Phi(-a), a = |x|: on [0, 6) by 16
// polynomials of degree 6, one per interval of width 0.375, in the centred variable u = a - (i + 1/2) 0.375
// (coefficients: least squares in relative error on 200 Chebyshev nodes per interval against double erfc,
// rounded to float). Phi(x) = tail for x < 0, 1 - tail otherwise; beyond a = 6 the tail (< 1e-9) is 0, as the
// float reference's erf has saturated by then. The interval's coefficients are picked by a 16-entry register
// permute, so there is no exp, no division and no branch. Measured over 4M evenly spaced floats in [-10, 10]
// against double (tests/engine/test_ops_misc.cpp): |GELU - exact| <= 9.1e-8 |x| (the CDF's error plus the
// product's rounding), relative <= 1.7e-7 for x > 0; 1.7x faster than the erfc/exp formulation it replaced
// (0.47 -> 0.28 ns per element on one Zen 5 core). The tail's relative error is ~2e-7 for a < 4, 4e-6 near 6.
template <class V>
typename V::type normal_cdf(typename V::type x) {
  using T = typename V::type;
  // kTail[k][i]: coefficient of u^k on interval i.
  static constexpr float kTail[7][16] = {
      {4.256343246e-01f, 2.868877053e-01f, 1.742507070e-01f, 9.467574209e-02f, 4.575362429e-02f,
       1.958007924e-02f, 7.394607179e-03f, 2.457901137e-03f, 7.175423088e-04f, 1.836699521e-04f,
       4.116747004e-05f, 8.070945114e-06f, 1.382814048e-06f, 2.068972123e-07f, 2.701671953e-08f,
       3.077343269e-09f},
      {-3.919909000e-01f, -3.405675888e-01f, -2.570739090e-01f, -1.685931832e-01f, -9.606150538e-02f,
       -4.755388945e-02f, -2.045267262e-02f, -7.642605342e-03f, -2.481190721e-03f, -6.998521276e-04f,
       -1.715062099e-04f, -3.651581210e-05f, -6.754756214e-06f, -1.085590611e-06f, -1.515829240e-07f,
       -1.838917818e-08f},
      {3.674915805e-02f, 9.578463435e-02f, 1.205033809e-01f, 1.106392592e-01f, 8.105188608e-02f,
       4.903995618e-02f, 2.492670529e-02f, 1.074741967e-02f, 3.954398911e-03f, 1.246610191e-03f,
       3.376513778e-04f, 7.873636787e-05f, 1.583111043e-05f, 2.747791314e-06f, 4.120883261e-07f,
       5.343783727e-08f},
      {6.303387135e-02f, 3.880148381e-02f, 5.189079326e-03f, -2.030500211e-02f, -2.958114445e-02f,
       -2.578949183e-02f, -1.684444211e-02f, -8.802092634e-03f, -3.788044909e-03f, -1.363684074e-03f,
       -4.145583371e-04f, -1.070843937e-04f, -2.360536746e-05f, -4.454531336e-06f, -7.213134836e-07f,
       -1.004079166e-07f},
      {-9.080224670e-03f, -2.142021060e-02f, -2.129871026e-02f, -1.177592576e-02f, -1.028734376e-03f,
       5.123767070e-03f, 6.109293550e-03f, 4.397259094e-03f, 2.359467791e-03f, 1.006884151e-03f,
       3.519294551e-04f, 1.023978475e-04f, 2.505262819e-05f, 5.188835075e-06f, 9.141435271e-07f,
       1.374736485e-07f},
      {-9.050821885e-03f, -3.401156049e-03f, 3.173098201e-03f, 6.090259179e-03f, 4.767522216e-03f,
       1.764846151e-03f, -4.355162382e-04f, -1.144013600e-03f, -9.342722478e-04f, -5.142822047e-04f,
       -2.164884063e-04f, -7.308249042e-05f, -2.026292714e-05f, -4.679293397e-06f, -9.081944654e-07f,
       -1.490787724e-07f},
      {1.499302918e-03f, 3.154307138e-03f, 2.307772636e-03f, 2.108659974e-04f, -1.205419772e-03f,
       -1.272559166e-03f, -6.189311971e-04f, -4.076163896e-05f, 1.821715559e-04f, 1.680361893e-04f,
       9.235183825e-05f, 3.735036807e-05f, 1.188103579e-05f, 3.066147428e-06f, 6.532894190e-07f,
       1.161963397e-07f},
  };
  const T zero = V::set1(0.0f), one = V::set1(1.0f);
  const T a = V::max(x, V::sub(zero, x));
  const T clamped = V::min(a, V::set1(5.99999952f));  // the largest float below 6: the index stays <= 15
  const auto interval = V::to_int(V::mul(clamped, V::set1(16.0f / 6.0f)));  // truncates
  const T u = V::sub(clamped, V::fmadd(V::to_float(interval), V::set1(0.375f), V::set1(0.1875f)));
  T tail = V::lookup16(kTail[6], interval);
  for (int k = 5; k >= 0; --k) tail = V::fmadd(tail, u, V::lookup16(kTail[k], interval));
  tail = V::select_lt(a, V::set1(6.0f), tail, zero);  // also 0 for a NaN x: the result is x * 1 = NaN
  return V::select_lt(x, zero, tail, V::sub(one, tail));
}

template <class V>
typename V::type unary_vec(Unary op, typename V::type x) {
  using T = typename V::type;
  const T zero = V::set1(0.0f), one = V::set1(1.0f), three = V::set1(3.0f), six = V::set1(6.0f);
  switch (op) {
    case Unary::Relu: return V::select_gt(x, zero, x, zero);
    case Unary::Relu6: return V::select_gt(x, zero, V::select_lt(x, six, x, six), zero);
    case Unary::Hardswish: {
      const T x3 = V::add(x, three);
      const T r = V::select_gt(x3, zero, V::select_lt(x3, six, x3, six), zero);
      return V::div(V::mul(x, r), six);
    }
    case Unary::Hardsigmoid: {
      const T x3 = V::add(x, three);
      const T r = V::select_gt(x3, zero, V::select_lt(x3, six, x3, six), zero);
      return V::div(r, six);
    }
    case Unary::Sigmoid: return V::div(one, V::add(one, exp_poly<V>(V::sub(zero, x))));
    case Unary::Silu: return V::div(x, V::add(one, exp_poly<V>(V::sub(zero, x))));
    case Unary::Gelu: return V::mul(x, normal_cdf<V>(x));
  }
  return x;
}

// gy * f'(x)
template <class V>
typename V::type unary_grad_vec(Unary op, typename V::type x, typename V::type gy) {
  using T = typename V::type;
  const T zero = V::set1(0.0f), one = V::set1(1.0f), three = V::set1(3.0f), six = V::set1(6.0f);
  switch (op) {
    case Unary::Relu: return V::select_gt(x, zero, gy, zero);
    case Unary::Relu6: return V::select_gt(x, zero, V::select_lt(x, six, gy, zero), zero);
    case Unary::Hardswish: {
      const T mid = V::mul(gy, V::add(V::div(x, three), V::set1(0.5f)));
      return V::select_lt(x, V::set1(-3.0f), zero, V::select_lt(x, three, mid, gy));
    }
    case Unary::Hardsigmoid:
      return V::select_gt(x, V::set1(-3.0f), V::select_lt(x, three, V::mul(gy, V::div(one, six)), zero), zero);
    case Unary::Sigmoid: {
      const T s = V::div(one, V::add(one, exp_poly<V>(V::sub(zero, x))));
      return V::mul(gy, V::mul(s, V::sub(one, s)));
    }
    case Unary::Silu: {
      const T s = V::div(one, V::add(one, exp_poly<V>(V::sub(zero, x))));
      return V::mul(gy, V::mul(s, V::add(one, V::mul(x, V::sub(one, s)))));
    }
    case Unary::Gelu: {
      // Phi(x) + x phi(x), phi(x) = exp(-x^2 / 2) / sqrt(2 pi)
      const T pdf = V::mul(exp_poly<V>(V::mul(V::set1(-0.5f), V::mul(x, x))), V::set1(0.39894228040143267794f));
      return V::mul(gy, V::fmadd(x, pdf, normal_cdf<V>(x)));
    }
  }
  return gy;
}

template <class V>
int64_t unary_forward(Unary op, const float* x, float* y, int64_t n) {
  const int64_t w = V::kWidth, full = n / w * w;
  for (int64_t i = 0; i < full; i += w) V::store(y + i, unary_vec<V>(op, V::load(x + i)));
  return full;
}

template <class V>
int64_t unary_backward(Unary op, const float* x, const float* gy, float* gx, int64_t n) {
  const int64_t w = V::kWidth, full = n / w * w;
  for (int64_t i = 0; i < full; i += w) V::store(gx + i, unary_grad_vec<V>(op, V::load(x + i), V::load(gy + i)));
  return full;
}

template <class V>
int64_t add(const float* a, const float* b, float* y, int64_t n) {
  const int64_t w = V::kWidth, full = n / w * w;
  for (int64_t i = 0; i < full; i += w) V::store(y + i, V::add(V::load(a + i), V::load(b + i)));
  return full;
}

template <class V>
int64_t mul(const float* a, const float* b, float* y, int64_t n) {
  const int64_t w = V::kWidth, full = n / w * w;
  for (int64_t i = 0; i < full; i += w) V::store(y + i, V::mul(V::load(a + i), V::load(b + i)));
  return full;
}

// x * a + b with one fused rounding (GCC contracts a separate mul and add into an FMA anyway under the ISA
// flags, so it is written as what it compiles to). It differs from the scalar reference by at most the rounding
// of the product, half an ulp of |x * a|.
template <class V>
int64_t affine(const float* x, float a, float b, float* y, int64_t n) {
  const int64_t w = V::kWidth, full = n / w * w;
  const auto va = V::set1(a), vb = V::set1(b);
  for (int64_t i = 0; i < full; i += w) V::store(y + i, V::fmadd(V::load(x + i), va, vb));
  return full;
}

template <class V>
int64_t affine_relu(const float* x, float a, float b, float* y, int64_t n) {
  const int64_t w = V::kWidth, full = n / w * w;
  const auto va = V::set1(a), vb = V::set1(b), zero = V::set1(0.0f);
  for (int64_t i = 0; i < full; i += w) {
    const auto v = V::fmadd(V::load(x + i), va, vb);
    V::store(y + i, V::select_gt(v, zero, v, zero));
  }
  return full;
}

template <class V>
int64_t affine_add_relu(const float* x, float a, float b, const float* r, float* y, int64_t n) {
  const int64_t w = V::kWidth, full = n / w * w;
  const auto va = V::set1(a), vb = V::set1(b), zero = V::set1(0.0f);
  for (int64_t i = 0; i < full; i += w) {
    const auto v = V::add(V::fmadd(V::load(x + i), va, vb), V::load(r + i));
    V::store(y + i, V::select_gt(v, zero, v, zero));
  }
  return full;
}

// gy, or 0 where the ReLU after the BatchNorm blocked it: the mask from y = x * a + b (+ residual) as affine,
// affine_relu and affine_add_relu compute it (one FMA, then the add), so it is the forward's own.
template <class V>
typename V::type batch_norm_masked(const BatchNormRowMask& mask, typename V::type xv, const float* gy, int64_t i) {
  const auto g = V::load(gy + i);
  if (!mask.relu) return g;
  const auto zero = V::set1(0.0f);
  auto y = V::fmadd(xv, V::set1(mask.a), V::set1(mask.b));
  if (mask.residual) y = V::add(y, V::load(mask.residual + i));
  return V::select_gt(y, zero, g, zero);
}

// Whole vectors only; blocks of kBatchNormSumBlock summed lane-wise in float, each block's lanes in double.
template <class V>
int64_t batch_norm_row_sums(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                            double* sum_gy, double* sum_gy_xc) {
  const int64_t w = V::kWidth, full = n / w * w;
  const auto vm = V::set1(mf);
  double total_g = 0.0, total_x = 0.0;
  for (int64_t i0 = 0; i0 < full; i0 += kBatchNormSumBlock) {
    const int64_t i1 = std::min(full, i0 + kBatchNormSumBlock);
    auto acc_g = V::set1(0.0f), acc_x = V::set1(0.0f);
    for (int64_t i = i0; i < i1; i += w) {
      const auto xv = V::load(x + i);
      const auto g = batch_norm_masked<V>(mask, xv, gy, i);
      if (mask.masked) V::store(mask.masked + i, g);
      acc_g = V::add(acc_g, g);
      acc_x = V::fmadd(g, V::sub(xv, vm), acc_x);
    }
    alignas(64) float lanes_g[V::kWidth], lanes_x[V::kWidth];
    V::store(lanes_g, acc_g);
    V::store(lanes_x, acc_x);
    for (int64_t l = 0; l < w; ++l) {
      total_g += lanes_g[l];
      total_x += lanes_x[l];
    }
  }
  *sum_gy = total_g;
  *sum_gy_xc = total_x;
  return full;
}

template <class V>
int64_t batch_norm_row_apply(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                             float kf, float bf, float cf, float* gx) {
  const int64_t w = V::kWidth, full = n / w * w;
  const auto vm = V::set1(mf), vk = V::set1(kf), vb = V::set1(bf), vc = V::set1(cf);
  for (int64_t i = 0; i < full; i += w) {
    const auto xv = V::load(x + i);
    const auto g = batch_norm_masked<V>(mask, xv, gy, i);
    V::store(gx + i, V::fmadd(vk, g, V::fmadd(vb, V::sub(xv, vm), vc)));
  }
  return full;
}

// LayerNorm over C of NV vectors of consecutive positions of one row of [outer, C, inner] (`x`, `y` point at
// the row's first channel, offset to the first position). Float, three passes over the C x (NV * kWidth)
// block, each lane summing its channels in order:
//   1. m = sum x / C
//   2. d = x - m:  s1 = sum d, s2 = sum d^2;  mean = m + s1 / C,  var = s2 / C - (s1 / C)^2
//      (the corrected two-pass algorithm: s1 / C removes the rounding error of m, which would otherwise grow
//      with C |mean| eps; what is left grows with C std eps)
//   3. y = (x - mean) * (invstd * w[c]) + b[c]
// NV accumulators per pass are NV independent add chains.
template <class V, int NV>
void layer_norm_positions(int64_t channels, int64_t inner, const float* x, const float* w, const float* b, float eps,
                          float* y, float* mean_out, float* invstd_out) {
  using T = typename V::type;
  constexpr int64_t W = V::kWidth;
  T mean[NV], s1[NV], s2[NV];
#pragma GCC unroll 8
  for (int v = 0; v < NV; ++v) s1[v] = V::set1(0.0f);
  for (int64_t c = 0; c < channels; ++c)
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) s1[v] = V::add(s1[v], V::load(x + c * inner + v * W));
  const T count = V::set1(static_cast<float>(channels));
#pragma GCC unroll 8
  for (int v = 0; v < NV; ++v) {
    mean[v] = V::div(s1[v], count);
    s1[v] = s2[v] = V::set1(0.0f);
  }
  for (int64_t c = 0; c < channels; ++c)
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) {
      const T d = V::sub(V::load(x + c * inner + v * W), mean[v]);
      s1[v] = V::add(s1[v], d);
      s2[v] = V::fmadd(d, d, s2[v]);
    }
  T invstd[NV];
#pragma GCC unroll 8
  for (int v = 0; v < NV; ++v) {
    const T delta = V::div(s1[v], count);
    mean[v] = V::add(mean[v], delta);
    const T var = V::max(V::sub(V::div(s2[v], count), V::mul(delta, delta)), V::set1(0.0f));
    invstd[v] = V::div(V::set1(1.0f), V::sqrt(V::add(var, V::set1(eps))));
    V::store(mean_out + v * W, mean[v]);
    V::store(invstd_out + v * W, invstd[v]);
  }
  for (int64_t c = 0; c < channels; ++c) {
    const T wc = V::set1(w ? w[c] : 1.0f), bc = V::set1(b ? b[c] : 0.0f);
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v)
      V::store(y + c * inner + v * W,
               V::fmadd(V::sub(V::load(x + c * inner + v * W), mean[v]), V::mul(invstd[v], wc), bc));
  }
}

// Positions [0, n) of one row: blocks of 4 vectors, then single vectors, then (n >= kWidth) one last vector
// ending at n that overlaps the previous one (recomputing those positions gives the same values). Returns how
// many positions were done: n, or 0 when n < kWidth (the caller does them).
template <class V>
int64_t layer_norm_row(int64_t channels, int64_t inner, const float* x, const float* w, const float* b, float eps,
                       int64_t n, float* y, float* mean, float* invstd) {
  constexpr int64_t W = V::kWidth;
  if (n < W) return 0;
  int64_t i = 0;
  for (; i + 4 * W <= n; i += 4 * W)
    layer_norm_positions<V, 4>(channels, inner, x + i, w, b, eps, y + i, mean + i, invstd + i);
  for (; i + W <= n; i += W) layer_norm_positions<V, 1>(channels, inner, x + i, w, b, eps, y + i, mean + i, invstd + i);
  if (i < n) {
    i = n - W;
    layer_norm_positions<V, 1>(channels, inner, x + i, w, b, eps, y + i, mean + i, invstd + i);
  }
  return n;
}

}  // namespace omniloc::kernels::simd
