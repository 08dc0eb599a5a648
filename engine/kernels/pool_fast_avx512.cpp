// AVX-512 bodies of the pooling fast paths: the 16-lane wrapper, then pool_simd.h.
#include <immintrin.h>

#include "engine/kernels/pool_fast.h"
#include "engine/kernels/pool_simd.h"

namespace omniloc::kernels::pool_detail {
namespace avx512 {
namespace {

struct Vec {
  using type = __m512;
  static constexpr int64_t kWidth = 16;
  static type load(const float* p) { return _mm512_loadu_ps(p); }
  static void store(float* p, type v) { _mm512_storeu_ps(p, v); }
  static type zero() { return _mm512_setzero_ps(); }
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
  // vmaxps(v, best) is (v > best) ? v : best, best on ties and on any NaN; then a NaN v replaces it.
  static type max_step(type best, type v) {
    return _mm512_mask_mov_ps(_mm512_max_ps(v, best), _mm512_cmp_ps_mask(v, v, _CMP_UNORD_Q), v);
  }
  static type evens(const float* p) {
    const __m512i idx = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    return _mm512_permutex2var_ps(_mm512_loadu_ps(p), idx, _mm512_loadu_ps(p + 16));
  }
  // The argmax path: int32 lanes, and the reference's step as a lane mask (v > best or v is NaN).
  using itype = __m512i;
  static itype lane_index(int64_t pos, int64_t stride) {
    const __m512i lanes = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    return _mm512_add_epi32(_mm512_set1_epi32(static_cast<int32_t>(pos)),
                            _mm512_mullo_epi32(lanes, _mm512_set1_epi32(static_cast<int32_t>(stride))));
  }
  static __mmask16 replaces(type best, type v) {
    return _mm512_cmp_ps_mask(v, best, _CMP_GT_OQ) | _mm512_cmp_ps_mask(v, v, _CMP_UNORD_Q);
  }
  static type pick(__mmask16 take, type v, type keep) { return _mm512_mask_blend_ps(take, keep, v); }
  static itype pick_index(__mmask16 take, itype v, itype keep) { return _mm512_mask_blend_epi32(take, keep, v); }
  static void store_index(int32_t* p, itype v) { _mm512_storeu_si512(p, v); }
};

void accumulate_max(float* acc, const float* row, int64_t n) { pool_simd::accumulate_max<Vec>(acc, row, n); }
void max_pool_plane(const PoolGeometry& g, const float* in, float* out, int64_t width, int64_t padded_len,
                    float* scratch) {
  pool_simd::max_pool_plane<Vec>(g, in, out, width, padded_len, scratch);
}
float plane_sum(const float* x, int64_t n, int64_t* done) { return pool_simd::plane_sum<Vec>(x, n, done); }
void max_argmax_run(const PoolGeometry& g, const float* in, int64_t oh, int64_t ow0, int64_t ow1, float* y,
                    int32_t* argmax) {
  pool_simd::max_argmax_run<Vec>(g, in, oh, ow0, ow1, y, argmax);
}

}  // namespace
}  // namespace avx512

const PoolKernels& avx512_pool_kernels() {
  static const PoolKernels k{avx512::accumulate_max, avx512::max_pool_plane, avx512::plane_sum,
                             avx512::max_argmax_run};
  return k;
}

}  // namespace omniloc::kernels::pool_detail
