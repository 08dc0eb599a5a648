// AVX-512 bodies of the element-wise kernels: the 16-lane vector wrapper, then the shared templates.
#include <immintrin.h>

#include "engine/kernels/pointwise_simd.h"

namespace omniloc::kernels::avx512 {

namespace {
struct Vec {
  using type = __m512;
  static constexpr int64_t kWidth = 16;
  static type load(const float* p) { return _mm512_loadu_ps(p); }
  static void store(float* p, type v) { _mm512_storeu_ps(p, v); }
  static type set1(float v) { return _mm512_set1_ps(v); }
  static type add(type a, type b) { return _mm512_add_ps(a, b); }
  static type sub(type a, type b) { return _mm512_sub_ps(a, b); }
  static type mul(type a, type b) { return _mm512_mul_ps(a, b); }
  static type div(type a, type b) { return _mm512_div_ps(a, b); }
  static type fmadd(type a, type b, type c) { return _mm512_fmadd_ps(a, b, c); }
  // max, min and sqrt zero-masked: the unmasked forms trip GCC 12's -Wuninitialized inside its own header
  // (_mm512_undefined_ps); same instructions, same operand order.
  static type max(type a, type b) { return _mm512_maskz_max_ps(0xFFFF, a, b); }
  static type min(type a, type b) { return _mm512_maskz_min_ps(0xFFFF, a, b); }
  static type sqrt(type a) { return _mm512_maskz_sqrt_ps(0xFFFF, a); }
  static type round(type a) { return _mm512_roundscale_ps(a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
  // 2^n for integral n in [-127, 128] (n comes from the clamped exp argument).
  static type pow2i(type n) {
    const __m512i e = _mm512_add_epi32(_mm512_cvtps_epi32(n), _mm512_set1_epi32(127));
    return _mm512_castsi512_ps(_mm512_slli_epi32(e, 23));
  }
  static __m512i to_int(type a) { return _mm512_cvttps_epi32(a); }
  static type to_float(__m512i i) { return _mm512_cvtepi32_ps(i); }
  static type lookup16(const float* table, __m512i i) { return _mm512_permutexvar_ps(i, _mm512_loadu_ps(table)); }
  static type select_gt(type a, type b, type t, type f) {
    return _mm512_mask_blend_ps(_mm512_cmp_ps_mask(a, b, _CMP_GT_OQ), f, t);
  }
  static type select_lt(type a, type b, type t, type f) {
    return _mm512_mask_blend_ps(_mm512_cmp_ps_mask(a, b, _CMP_LT_OQ), f, t);
  }
  static type select_le(type a, type b, type t, type f) {
    return _mm512_mask_blend_ps(_mm512_cmp_ps_mask(a, b, _CMP_LE_OQ), f, t);
  }
};
}  // namespace

int64_t unary_forward(Unary op, const float* x, float* y, int64_t n) { return simd::unary_forward<Vec>(op, x, y, n); }
int64_t unary_backward(Unary op, const float* x, const float* gy, float* gx, int64_t n) {
  return simd::unary_backward<Vec>(op, x, gy, gx, n);
}
int64_t add(const float* a, const float* b, float* y, int64_t n) { return simd::add<Vec>(a, b, y, n); }
int64_t mul(const float* a, const float* b, float* y, int64_t n) { return simd::mul<Vec>(a, b, y, n); }
int64_t affine(const float* x, float a, float b, float* y, int64_t n) { return simd::affine<Vec>(x, a, b, y, n); }
int64_t affine_relu(const float* x, float a, float b, float* y, int64_t n) {
  return simd::affine_relu<Vec>(x, a, b, y, n);
}
int64_t affine_add_relu(const float* x, float a, float b, const float* r, float* y, int64_t n) {
  return simd::affine_add_relu<Vec>(x, a, b, r, y, n);
}
int64_t batch_norm_row_sums(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                            double* sum_gy, double* sum_gy_xc) {
  return simd::batch_norm_row_sums<Vec>(x, gy, n, mf, mask, sum_gy, sum_gy_xc);
}
int64_t batch_norm_row_apply(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                             float kf, float bf, float cf, float* gx) {
  return simd::batch_norm_row_apply<Vec>(x, gy, n, mf, mask, kf, bf, cf, gx);
}
int64_t layer_norm_row(int64_t channels, int64_t inner, const float* x, const float* w, const float* b, float eps,
                       int64_t n, float* y, float* mean, float* invstd) {
  return simd::layer_norm_row<Vec>(channels, inner, x, w, b, eps, n, y, mean, invstd);
}

}  // namespace omniloc::kernels::avx512
