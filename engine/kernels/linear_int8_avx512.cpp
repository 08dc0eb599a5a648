// AVX512_VNNI rows of the W8A8 linear layer (linear_int8.h): 64 weights (one input group) a step, their sign bits
// flipped to make them unsigned, one VPDPBUSD per image started from the inputs' -128 offsets (16 int32 lanes of 4
// products, the group's exact sum once added up), converted to FP32 and added in with the group's input scale.
#include <immintrin.h>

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

}  // namespace

RowsFn avx512_vnni_rows() { return rows; }

}  // namespace omniloc::kernels::linear_int8_detail
