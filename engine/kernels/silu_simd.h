// SiLU, silu(v) = v / (1 + exp(-v)), on one register of each ISA, for the stores that fuse it (the direct
// convolution kernels through conv2d_pointwise_activation.h, the BF16 GEMM through gemm_store_avx512.h).
//
// The vector forms run the element-wise ops' own vector SiLU (simd::unary_vec<Unary::Silu> of pointwise_simd.h:
// the same polynomial exp, the same division) on an adaptor with the same intrinsics as pointwise_avx2.cpp /
// pointwise_avx512.cpp, so a fused store gives bit for bit what a conv followed by ops::silu gives on the lanes
// the op computes in vectors. The scalar form is the reference's (unary_reference<float>: std::exp). Between the two
// the difference is that of the polynomial exp: tests/engine/test_silu_fused.cpp measures it (at most 3.06 ulp of
// the result over [-87, 100] on AVX2 and AVX-512; it asserts 4). Below -87.3 the exp's argument is clamped: the
// result stays near v * 1e-38 where the reference's underflows to -0.
//
// Each ISA's form exists only where its flags are on (the *_avx2.cpp / *_avx512.cpp translation units), and all
// of it is in an anonymous namespace, so no translation unit can link another ISA's copy.
#pragma once

#include <cmath>

#include "engine/kernels/pointwise.h"

#if defined(__AVX2__) || defined(__AVX512F__)
#include <immintrin.h>

#include "engine/kernels/pointwise_simd.h"
#endif

namespace omniloc::kernels::silu_detail {
namespace {

// unary_reference(Unary::Silu, v) written out (a template instantiated in an ISA translation unit could be
// linked into another's path; this copy is in the anonymous namespace).
inline float silu(float v) { return v / (1.0f + std::exp(-v)); }

#if defined(__AVX2__)
// The subset of pointwise_avx2.cpp's Vec that the SiLU body uses, with the same intrinsics.
struct SiluVecAvx2 {
  using type = __m256;
  static type set1(float v) { return _mm256_set1_ps(v); }
  static type add(type a, type b) { return _mm256_add_ps(a, b); }
  static type sub(type a, type b) { return _mm256_sub_ps(a, b); }
  static type mul(type a, type b) { return _mm256_mul_ps(a, b); }
  static type div(type a, type b) { return _mm256_div_ps(a, b); }
  static type fmadd(type a, type b, type c) { return _mm256_fmadd_ps(a, b, c); }
  static type max(type a, type b) { return _mm256_max_ps(a, b); }
  static type min(type a, type b) { return _mm256_min_ps(a, b); }
  static type round(type a) { return _mm256_round_ps(a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
  static type pow2i(type n) {
    const __m256i e = _mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127));
    return _mm256_castsi256_ps(_mm256_slli_epi32(e, 23));
  }
};
inline __m256 silu(__m256 v) {
  const __m256 one = _mm256_set1_ps(1.0f);
  return _mm256_div_ps(v, _mm256_add_ps(one, simd::exp_poly<SiluVecAvx2>(_mm256_sub_ps(_mm256_setzero_ps(), v))));
}
#endif

#if defined(__AVX512F__)
// The subset of pointwise_avx512.cpp's Vec that the SiLU body uses, with the same intrinsics (max / min
// zero-masked as there).
struct SiluVecAvx512 {
  using type = __m512;
  static type set1(float v) { return _mm512_set1_ps(v); }
  static type add(type a, type b) { return _mm512_add_ps(a, b); }
  static type sub(type a, type b) { return _mm512_sub_ps(a, b); }
  static type mul(type a, type b) { return _mm512_mul_ps(a, b); }
  static type div(type a, type b) { return _mm512_div_ps(a, b); }
  static type fmadd(type a, type b, type c) { return _mm512_fmadd_ps(a, b, c); }
  static type max(type a, type b) { return _mm512_maskz_max_ps(0xFFFF, a, b); }
  static type min(type a, type b) { return _mm512_maskz_min_ps(0xFFFF, a, b); }
  // Zero-masked too (the same instructions): inlined into the fused expansion + depthwise kernel's projection,
  // the unmasked forms trip GCC 12's -Wuninitialized inside its own header (_mm512_undefined_*).
  static type round(type a) {
    return _mm512_maskz_roundscale_ps(0xFFFF, a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  }
  static type pow2i(type n) {
    const __m512i e = _mm512_add_epi32(_mm512_maskz_cvtps_epi32(0xFFFF, n), _mm512_set1_epi32(127));
    return _mm512_castsi512_ps(_mm512_maskz_slli_epi32(0xFFFF, e, 23));
  }
};
inline __m512 silu(__m512 v) {
  const __m512 one = _mm512_set1_ps(1.0f);
  return _mm512_div_ps(v, _mm512_add_ps(one, simd::exp_poly<SiluVecAvx512>(_mm512_sub_ps(_mm512_setzero_ps(), v))));
}
#endif

}  // namespace
}  // namespace omniloc::kernels::silu_detail
