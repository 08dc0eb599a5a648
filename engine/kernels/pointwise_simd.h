// The element-wise kernels written once against a thin vector wrapper V (pointwise_avx2.cpp and
// pointwise_avx512.cpp each define one and instantiate these templates). Every template here depends on V, so
// the AVX2 and AVX-512 instantiations are distinct symbols and the linker can never mix them up; nothing in
// this header is a non-template inline function for the same reason.
//
// V provides: kWidth, load, store, set1, add, sub, mul, div, fmadd (a*b+c), max, min, exp, and
// select_{gt,lt,le}(a, b, t, f) = (a op b) ? t : f lane-wise.
//
// The bodies mirror unary_reference() in pointwise.h operation for operation (same divisions, same
// comparisons), so relu/relu6/hardswish/hardsigmoid match the reference bit for bit; sigmoid and silu differ
// only by the polynomial exp (a few ulp), GELU by the polynomial erfc (about 6e-7 relative).
#pragma once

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

// Polynomial evaluation by Horner's rule, highest coefficient last in `c`.
template <class V, int N>
typename V::type horner(typename V::type x, const float (&c)[N]) {
  typename V::type r = V::set1(c[N - 1]);
  for (int k = N - 2; k >= 0; --k) r = V::fmadd(r, x, V::set1(c[k]));
  return r;
}

// The standard normal CDF Phi(x) = erfc(-x / sqrt 2) / 2, for GELU. With z = |x| / sqrt 2:
//   z < 1:  erfc(z) = 1 - z P(z^2)            (P: degree-7 least-squares fit of erf(z)/z on Chebyshev nodes)
//   z >= 1: erfc(z) = exp(-z^2) R(1/z)        (R: degree-11 fit of erfc(z) exp(z^2) on z in [1, 4]; beyond 4,
//                                              erfc < 1.6e-8 and R(1/4) keeps it tiny and positive)
// Relative error of erfc about 6e-7 (float evaluation, measured against math.erfc). Computing the negative
// tail as erfc(z) / 2 avoids the cancellation in 1 + erf(x / sqrt 2), so it is as accurate as the reference.
template <class V>
typename V::type normal_cdf(typename V::type x) {
  using T = typename V::type;
  static constexpr float kP[] = {1.128379167e+00f,  -3.761263848e-01f, 1.128378262e-01f,  -2.686543831e-02f,
                                 5.221053413e-03f,  -8.484396555e-04f, 1.126825393e-04f,  -9.673590925e-06f};
  static constexpr float kR[] = {-1.023718615e-05f, 5.645414333e-01f,  -5.264400550e-03f, -2.363925395e-01f,
                                 -2.562643421e-01f, 1.389015724e+00f,  -2.417826980e+00f, 2.562922558e+00f,
                                 -1.804105368e+00f, 8.302111116e-01f,  -2.274798996e-01f, 2.823651625e-02f};
  const T one = V::set1(1.0f), half = V::set1(0.5f);
  const T z = V::mul(V::max(x, V::sub(V::set1(0.0f), x)), V::set1(0.70710678118654752f));
  const T z2 = V::mul(z, z);
  const T erfc_small = V::sub(one, V::mul(z, horner<V>(z2, kP)));
  const T zc = V::min(V::max(z, one), V::set1(4.0f));
  const T erfc_large = V::mul(exp_poly<V>(V::sub(V::set1(0.0f), z2)), horner<V>(V::div(one, zc), kR));
  const T tail = V::mul(half, V::select_lt(z, one, erfc_small, erfc_large));  // Phi(-|x|)
  return V::select_lt(x, V::set1(0.0f), tail, V::sub(one, tail));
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

}  // namespace omniloc::kernels::simd
