// AVX2 GEMV kernels: the 8-lane vector wrapper, then the shared templates of gemv_simd.h.
#include <immintrin.h>

#include "engine/kernels/gemv.h"
#include "engine/kernels/gemv_simd.h"

namespace omniloc::kernels::gemv_detail {
namespace avx2 {
namespace {

struct Vec {
  using type = __m256;
  using mask = __m256i;
  static constexpr int64_t kWidth = 8;
  static type zero() { return _mm256_setzero_ps(); }
  static type load(const float* p) { return _mm256_loadu_ps(p); }
  static type load_masked(const float* p, mask m) { return _mm256_maskload_ps(p, m); }
  // Lane i is on (sign bit set) when i < n.
  static mask tail_mask(int64_t n) {
    return _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(n)), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
  }
  static type set1(float v) { return _mm256_set1_ps(v); }
  static type fmadd(type a, type b, type c) { return _mm256_fmadd_ps(a, b, c); }
  static type add(type a, type b) { return _mm256_add_ps(a, b); }
  static float reduce_add(type a) {
    const __m128 s = _mm_add_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps(a, 1));
    const __m128 t = _mm_add_ps(s, _mm_movehl_ps(s, s));
    return _mm_cvtss_f32(_mm_add_ss(t, _mm_movehdup_ps(t)));
  }
  static void store(float* p, type v) { _mm256_storeu_ps(p, v); }
  static void store_masked(float* p, mask m, type v) { _mm256_maskstore_ps(p, m, v); }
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
}  // namespace avx2

const GemvKernels& avx2_gemv_kernels() {
  static const GemvKernels k{avx2::dot, avx2::axpy, avx2::panel};
  return k;
}

}  // namespace omniloc::kernels::gemv_detail
