// The W8A8 linear layer's input quantisation on AVX-512 (linear_int8.h): quantise_inputs' arithmetic on vectors,
// the same bits. The group's largest |x| (exact in any order), the same scalar division for its scale, each input
// divided by it and rounded to nearest even (VRNDSCALEPS, as std::nearbyint), clamped, narrowed; each 4 inputs'
// sum for the offsets from the int32 lanes before narrowing. (The plain loops' division and rounding per input
// were 0.08 ms of AlexNet's query.)
#include <immintrin.h>

#include <algorithm>
#include <limits>

#include "engine/kernels/linear_int8.h"

namespace omniloc::kernels::linear_int8_detail {
namespace {

// -128 times the sum of each 4 consecutive lanes of q, in 4 int32 at out.
inline void store_offsets(__m512i q, int32_t* out) {
  __m512i s = _mm512_add_epi32(q, _mm512_shuffle_epi32(q, _MM_PERM_CDAB));  // pairs
  s = _mm512_add_epi32(s, _mm512_shuffle_epi32(s, _MM_PERM_BADC));          // quads, in each lane of a quad
  const __m512i first = _mm512_maskz_compress_epi32(0x1111, _mm512_mullo_epi32(s, _mm512_set1_epi32(-128)));
  _mm_storeu_si128(reinterpret_cast<__m128i*>(out), _mm512_castsi512_si128(first));
}

void quantise(const float* x, int64_t batch, int64_t in, int8_t* p, float* t, int32_t* offset) {
  const int64_t padded = (in + kInputGroup - 1) / kInputGroup * kInputGroup, groups = padded / kInputGroup;
  const __m512 abs_mask = _mm512_castsi512_ps(_mm512_set1_epi32(0x7fffffff));
  const __m512 inf = _mm512_set1_ps(std::numeric_limits<float>::infinity());
  const __m512 lo = _mm512_set1_ps(-127.0f), hi = _mm512_set1_ps(127.0f);
  for (int64_t b = 0; b < batch; ++b) {
    const float* xb = x + b * in;
    int8_t* pb = p + b * padded;
    int32_t* ob = offset + b * (padded / 4);
    for (int64_t g = 0; g < groups; ++g) {
      const int64_t k0 = g * kInputGroup, n = std::min(kInputGroup, in - k0);
      __m512 v[4];
      __mmask16 bad = 0;
      __m512 peak = _mm512_setzero_ps();
      for (int i = 0; i < 4; ++i) {
        const int64_t live = std::clamp<int64_t>(n - 16 * i, 0, 16);
        const __mmask16 m = static_cast<__mmask16>((1u << live) - 1u);
        v[i] = _mm512_maskz_loadu_ps(m, xb + k0 + 16 * i);  // past in: 0, quantised to 0
        const __m512 a = _mm512_and_ps(v[i], abs_mask);
        bad |= _mm512_cmp_ps_mask(a, inf, _CMP_NLT_UQ);  // an infinity or a NaN
        peak = _mm512_max_ps(peak, a);
      }
      const float scale = bad ? std::numeric_limits<float>::quiet_NaN() : _mm512_reduce_max_ps(peak) / 127.0f;
      t[b * groups + g] = scale;
      __m512i q[4] = {_mm512_setzero_si512(), _mm512_setzero_si512(), _mm512_setzero_si512(), _mm512_setzero_si512()};
      if (scale > 0.0f) {
        const __m512 s = _mm512_set1_ps(scale);
        for (int i = 0; i < 4; ++i) {
          const __m512 r = _mm512_roundscale_ps(_mm512_div_ps(v[i], s), _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
          q[i] = _mm512_cvtps_epi32(_mm512_min_ps(_mm512_max_ps(r, lo), hi));
        }
      }
      const __m256i low = _mm256_set_m128i(_mm512_cvtepi32_epi8(q[1]), _mm512_cvtepi32_epi8(q[0]));
      const __m256i high = _mm256_set_m128i(_mm512_cvtepi32_epi8(q[3]), _mm512_cvtepi32_epi8(q[2]));
      _mm512_storeu_si512(pb + k0, _mm512_inserti64x4(_mm512_castsi256_si512(low), high, 1));
      for (int i = 0; i < 4; ++i) store_offsets(q[i], ob + k0 / 4 + 4 * i);
    }
  }
}

}  // namespace

QuantiseFn avx512_quantise() { return quantise; }

}  // namespace omniloc::kernels::linear_int8_detail
