// AVX-512 instantiation of the depthwise kernels (conv2d_depthwise_impl.h): 16 floats per vector.
#include "engine/kernels/conv2d_depthwise.h"
#include "engine/kernels/simd_vec.h"

namespace omniloc::kernels {
namespace {
struct VecAvx512 : VecOpsAvx512 {
  // The fused expansion's register tile (channels x vectors of pixels) and channels per work item.
  static constexpr int expand_channels = 6, expand_vectors = 4, expand_block = 24;
  static constexpr int grouped_vectors = 4;
  // The fused kernel's projection: the direct pointwise kernel's register tile (conv2d_pointwise_*.cpp).
  static constexpr int pointwise_rows = 6, pointwise_vectors = 4;
  static float hsum(reg a) { return _mm512_reduce_add_ps(a); }
  // The narrow-map kernel's row operations (conv2d_depthwise_impl.h, forward_narrow_planes).
  static constexpr bool narrow_rows = true;
  using lane_index = __m512i;
  // Lane i takes lane i + s of the pair (a, b) (0..15 from a, 16..31 from b).
  static lane_index make_lane_index(int64_t s) {
    alignas(64) int32_t index[16];
    for (int i = 0; i < 16; ++i) index[i] = static_cast<int32_t>(i + s);
    return _mm512_load_si512(index);
  }
  static reg permute_pair(reg a, lane_index index, reg b) { return _mm512_permutex2var_ps(a, index, b); }
  struct lane_shift {
    __m512i index;
    __mmask16 valid;
  };
  // Lane i of the shifted row is lane stride * i + s of the row (of the pair of vectors, for stride 2): zero
  // where that is outside [0, n_in) or i >= n_out.
  static lane_shift make_lane_shift(int64_t s, int64_t stride, int64_t n_in, int64_t n_out) {
    alignas(64) int32_t index[16];
    unsigned valid = 0;
    for (int i = 0; i < 16; ++i) {
      const int64_t src = stride * i + s;
      const bool ok = src >= 0 && src < n_in && i < n_out;
      index[i] = ok ? static_cast<int32_t>(src) : 0;
      if (ok) valid |= 1u << i;
    }
    return {_mm512_load_si512(index), static_cast<__mmask16>(valid)};
  }
  static reg apply_lane_shift(reg row, const lane_shift& sh) {
    return _mm512_maskz_permutexvar_ps(sh.valid, sh.index, row);
  }
  static reg apply_lane_shift2(reg lo, reg hi, const lane_shift& sh) {
    return _mm512_maskz_permutex2var_ps(sh.valid, lo, sh.index, hi);
  }
  static __mmask16 first_lanes(int64_t n) { return static_cast<__mmask16>((1u << n) - 1u); }
  static reg load_first(const float* p, int64_t n) { return _mm512_maskz_loadu_ps(first_lanes(n), p); }
  static void store_first(float* p, reg v, int64_t n) { _mm512_mask_storeu_ps(p, first_lanes(n), v); }
  static void deinterleave2(reg a, reg b, reg& even, reg& odd) {
    const __m512i ie = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    const __m512i io = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    even = _mm512_permutex2var_ps(a, ie, b);
    odd = _mm512_permutex2var_ps(a, io, b);
  }
  static void deinterleave2(const float* src, float* even, float* odd) {
    reg e, o;
    deinterleave2(_mm512_loadu_ps(src), _mm512_loadu_ps(src + 16), e, o);
    _mm512_storeu_ps(even, e);
    _mm512_storeu_ps(odd, o);
  }
  static void interleave2(const float* even, const float* odd, float* dst) {
    const __m512 e = _mm512_loadu_ps(even), o = _mm512_loadu_ps(odd);
    const __m512i lo = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
    const __m512i hi = _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
    _mm512_storeu_ps(dst, _mm512_permutex2var_ps(e, lo, o));
    _mm512_storeu_ps(dst + 16, _mm512_permutex2var_ps(e, hi, o));
  }
};
}  // namespace
}  // namespace omniloc::kernels

#include "engine/kernels/conv2d_depthwise_impl.h"
#include "engine/kernels/conv2d_depthwise_backward_impl.h"
#include "engine/kernels/conv2d_grouped_impl.h"
#include "engine/kernels/conv2d_expand_depthwise_impl.h"

namespace omniloc::kernels {
DepthwiseKernels depthwise_kernels_avx512() {
  return {depthwise_detail::forward<VecAvx512>, depthwise_detail::backward_input<VecAvx512>,
          depthwise_detail::backward_weight<VecAvx512>, depthwise_detail::grouped_forward<VecAvx512>,
          depthwise_detail::grouped_backward_input<VecAvx512>, depthwise_detail::grouped_backward_weight<VecAvx512>};
}
ExpandDepthwiseFn expand_depthwise_avx512() { return expand_depthwise_detail::forward<VecAvx512>; }
}  // namespace omniloc::kernels
