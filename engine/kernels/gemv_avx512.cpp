// AVX-512 GEMV kernels: the 16-lane vector wrapper, then the shared templates of gemv_simd.h.
#include <immintrin.h>

#include "engine/kernels/gemv.h"
#include "engine/kernels/gemv_simd.h"

namespace omniloc::kernels::gemv_detail {
namespace avx512 {
namespace {

struct Vec {
  using type = __m512;
  using mask = __mmask16;
  static constexpr int64_t kWidth = 16;
  static type zero() { return _mm512_setzero_ps(); }
  static type load(const float* p) { return _mm512_loadu_ps(p); }
  static type load_masked(const float* p, mask m) { return _mm512_maskz_loadu_ps(m, p); }
  static mask tail_mask(int64_t n) { return static_cast<mask>((1u << n) - 1u); }
  static type set1(float v) { return _mm512_set1_ps(v); }
  static type fmadd(type a, type b, type c) { return _mm512_fmadd_ps(a, b, c); }
  static type add(type a, type b) { return _mm512_add_ps(a, b); }
  // _mm512_reduce_add_ps and the unmasked extracts trip GCC 12's -Wuninitialized inside its own headers
  // (_mm512_undefined_*, also behind _mm512_castps512_ps256); zero-masked extracts do the same without it.
  static float reduce_add(type a) {
    const __m512d d = _mm512_castps_pd(a);
    const __m256 s8 = _mm256_add_ps(_mm256_castpd_ps(_mm512_maskz_extractf64x4_pd(0xF, d, 0)),
                                    _mm256_castpd_ps(_mm512_maskz_extractf64x4_pd(0xF, d, 1)));
    const __m128 s = _mm_add_ps(_mm256_castps256_ps128(s8), _mm256_extractf128_ps(s8, 1));
    const __m128 t = _mm_add_ps(s, _mm_movehl_ps(s, s));
    return _mm_cvtss_f32(_mm_add_ss(t, _mm_movehdup_ps(t)));
  }
  static void store(float* p, type v) { _mm512_storeu_ps(p, v); }
  static void store_masked(float* p, mask m, type v) { _mm512_mask_storeu_ps(p, m, v); }
};

void dot(const float* rows, int64_t ld, int64_t count, const float* x, int64_t k, float* out) {
  gemv_simd::dot<Vec>(rows, ld, count, x, k, out);
}
void axpy(const float* mat, int64_t ld, int64_t count, const float* x, int64_t k, float* out) {
  gemv_simd::axpy<Vec>(mat, ld, count, x, k, out);
}
void panel(const float* a, int64_t mr, const float* x, int64_t kc, float* out) {
  gemv_simd::panel<Vec>(a, mr, x, kc, out);
}

}  // namespace
}  // namespace avx512

const GemvKernels& avx512_gemv_kernels() {
  static const GemvKernels k{avx512::dot, avx512::axpy, avx512::panel};
  return k;
}

}  // namespace omniloc::kernels::gemv_detail
