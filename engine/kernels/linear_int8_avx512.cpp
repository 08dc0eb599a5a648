// AVX512_VNNI rows of the W8A8 linear layer (linear_int8.h): 64 weights (one input group) a step, their sign bits
// flipped to make them unsigned, one VPDPBUSD per image started from the inputs' -128 offsets (16 int32 lanes of 4
// products, the group's exact sum once added up), converted to FP32 and added in with the group's input scale.
#include <immintrin.h>

#include <algorithm>
#include <limits>
#include <type_traits>

#include "engine/kernels/linear_int8.h"
#include "engine/kernels/linear_rows.h"

// Only this file's functions use VNNI, and the driver calls them only when the CPU has it.
#pragma GCC target("avx512vnni")

namespace omniloc::kernels::linear_int8_detail {
namespace {

template <int B>
void rows_batch(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const QuantisedInputs& x, float* y,
                int64_t ldy) {
  const int64_t full = in / kInputGroup, groups = x.padded / kInputGroup;
  const __mmask64 tail = (in % kInputGroup) ? (~__mmask64(0) >> (kInputGroup - in % kInputGroup)) : 0;
  const __m512i sign = _mm512_set1_epi8(static_cast<char>(0x80));
  for (int64_t j = j0; j < j1; ++j) {
    const int8_t* row = q + j * in;
    // Two sums per image, even and odd groups: an FMA's latency is 4 cycles, about a group's other work.
    __m512 acc[B][2];
    for (int b = 0; b < B; ++b) acc[b][0] = acc[b][1] = _mm512_setzero_ps();
    // The chain must be known at compile time, or the sums leave the registers.
    const auto group = [&](int64_t g, __m512i w, auto chain) {
      linear_rows_detail::prefetch_line(row, in + g * kInputGroup);  // the next row's same line
      w = _mm512_xor_si512(w, sign);  // q + 128
      for (int b = 0; b < B; ++b) {
        const __m512i lanes =
            _mm512_dpbusd_epi32(_mm512_loadu_si512(x.offset + b * (x.padded / 4) + g * 16), w,
                                _mm512_loadu_si512(x.p + b * x.padded + g * kInputGroup));
        acc[b][chain] = _mm512_fmadd_ps(_mm512_cvtepi32_ps(lanes), _mm512_set1_ps(x.t[b * groups + g]), acc[b][chain]);
      }
    };
    int64_t g = 0;
    for (; g + 2 <= full; g += 2) {
      group(g, _mm512_loadu_si512(row + g * kInputGroup), std::integral_constant<int, 0>{});
      group(g + 1, _mm512_loadu_si512(row + (g + 1) * kInputGroup), std::integral_constant<int, 1>{});
    }
    if (g < full) {
      group(g, _mm512_loadu_si512(row + g * kInputGroup), std::integral_constant<int, 0>{});
      ++g;
    }
    // The last partial group: masked-off weights read as 0, flipped to 128, meet padding inputs of 0.
    if (tail) group(g, _mm512_maskz_loadu_epi8(tail, row + g * kInputGroup), std::integral_constant<int, 1>{});
    for (int b = 0; b < B; ++b) y[b * ldy + j] = _mm512_reduce_add_ps(_mm512_add_ps(acc[b][0], acc[b][1]));
  }
}

void rows(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const QuantisedInputs& x, int64_t batch, float* y,
          int64_t ldy) {
  linear_rows_detail::with_batch(batch, [&](auto b) { rows_batch<decltype(b)::value>(q, in, j0, j1, x, y, ldy); });
}

// quantise_inputs' arithmetic on vectors: the group's largest |x| (exact in any order), the same scalar division
// for its scale, each input divided by it and rounded to nearest even (VRNDSCALEPS, as std::nearbyint), clamped,
// narrowed; the 4-input sums for the offsets by VPDPBUSD against bytes of 1.
void quantise(const float* x, int64_t batch, int64_t in, int8_t* p, float* t, int32_t* offset) {
  const int64_t padded = (in + kInputGroup - 1) / kInputGroup * kInputGroup, groups = padded / kInputGroup;
  const __m512 abs_mask = _mm512_castsi512_ps(_mm512_set1_epi32(0x7fffffff));
  const __m512 inf = _mm512_set1_ps(std::numeric_limits<float>::infinity());
  const __m512 lo = _mm512_set1_ps(-127.0f), hi = _mm512_set1_ps(127.0f);
  const __m512i ones = _mm512_set1_epi8(1);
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
      const float scale =
          bad ? std::numeric_limits<float>::quiet_NaN() : _mm512_reduce_max_ps(peak) / 127.0f;
      t[b * groups + g] = scale;
      __m512i bytes = _mm512_setzero_si512();
      if (scale > 0.0f) {
        const __m512 s = _mm512_set1_ps(scale);
        __m128i q[4];
        for (int i = 0; i < 4; ++i) {
          const __m512 r = _mm512_roundscale_ps(_mm512_div_ps(v[i], s), _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
          q[i] = _mm512_cvtepi32_epi8(_mm512_cvtps_epi32(_mm512_min_ps(_mm512_max_ps(r, lo), hi)));
        }
        bytes = _mm512_inserti64x4(_mm512_castsi256_si512(_mm256_set_m128i(q[1], q[0])), _mm256_set_m128i(q[3], q[2]),
                                   1);
      }
      _mm512_storeu_si512(pb + k0, bytes);
      const __m512i sums = _mm512_dpbusd_epi32(_mm512_setzero_si512(), ones, bytes);
      _mm512_storeu_si512(ob + k0 / 4, _mm512_mullo_epi32(sums, _mm512_set1_epi32(-128)));
    }
  }
}

}  // namespace

RowsFn avx512_vnni_rows() { return rows; }
QuantiseFn avx512_vnni_quantise() { return quantise; }

}  // namespace omniloc::kernels::linear_int8_detail
