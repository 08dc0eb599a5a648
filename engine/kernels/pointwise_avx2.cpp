// AVX2 bodies of the element-wise kernels: the 8-lane vector wrapper, then the shared templates.
#include <immintrin.h>

#include "engine/kernels/pointwise_simd.h"

namespace omniloc::kernels::avx2 {

namespace {
struct Vec {
  using type = __m256;
  static constexpr int64_t kWidth = 8;
  static type load(const float* p) { return _mm256_loadu_ps(p); }
  static void store(float* p, type v) { _mm256_storeu_ps(p, v); }
  static type set1(float v) { return _mm256_set1_ps(v); }
  static type add(type a, type b) { return _mm256_add_ps(a, b); }
  static type sub(type a, type b) { return _mm256_sub_ps(a, b); }
  static type mul(type a, type b) { return _mm256_mul_ps(a, b); }
  static type div(type a, type b) { return _mm256_div_ps(a, b); }
  static type fmadd(type a, type b, type c) { return _mm256_fmadd_ps(a, b, c); }
  static type max(type a, type b) { return _mm256_max_ps(a, b); }
  static type sqrt(type a) { return _mm256_sqrt_ps(a); }
  static type min(type a, type b) { return _mm256_min_ps(a, b); }
  static type round(type a) { return _mm256_round_ps(a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
  static type pow2i(type n) {
    const __m256i e = _mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127));
    return _mm256_castsi256_ps(_mm256_slli_epi32(e, 23));
  }
  static __m256i to_int(type a) { return _mm256_cvttps_epi32(a); }
  static type to_float(__m256i i) { return _mm256_cvtepi32_ps(i); }
  // Two 8-entry permutes (each uses the index's low 3 bits) and a blend on i > 7.
  static type lookup16(const float* table, __m256i i) {
    const __m256 lo = _mm256_permutevar8x32_ps(_mm256_loadu_ps(table), i);
    const __m256 hi = _mm256_permutevar8x32_ps(_mm256_loadu_ps(table + 8), i);
    return _mm256_blendv_ps(lo, hi, _mm256_castsi256_ps(_mm256_cmpgt_epi32(i, _mm256_set1_epi32(7))));
  }
  static type select_gt(type a, type b, type t, type f) {
    return _mm256_blendv_ps(f, t, _mm256_cmp_ps(a, b, _CMP_GT_OQ));
  }
  static type select_lt(type a, type b, type t, type f) {
    return _mm256_blendv_ps(f, t, _mm256_cmp_ps(a, b, _CMP_LT_OQ));
  }
  static type select_le(type a, type b, type t, type f) {
    return _mm256_blendv_ps(f, t, _mm256_cmp_ps(a, b, _CMP_LE_OQ));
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

}  // namespace omniloc::kernels::avx2
