// AVX-512 instantiation of the depthwise kernels (conv2d_depthwise_impl.h): 16 floats per vector.
#include "engine/kernels/conv2d_depthwise.h"
#include "engine/kernels/simd_vec.h"

namespace omniloc::kernels {
namespace {
struct VecAvx512 : VecOpsAvx512 {
  // The fused expansion's register tile (channels x vectors of pixels) and channels per work item.
  static constexpr int expand_channels = 6, expand_vectors = 4, expand_block = 24;
  static constexpr int grouped_vectors = 4;
  static float hsum(reg a) { return _mm512_reduce_add_ps(a); }
  static void deinterleave2(const float* src, float* even, float* odd) {
    const __m512 a = _mm512_loadu_ps(src), b = _mm512_loadu_ps(src + 16);
    const __m512i ie = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    const __m512i io = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    _mm512_storeu_ps(even, _mm512_permutex2var_ps(a, ie, b));
    _mm512_storeu_ps(odd, _mm512_permutex2var_ps(a, io, b));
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
