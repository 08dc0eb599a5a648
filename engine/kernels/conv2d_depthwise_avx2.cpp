// AVX2 + FMA instantiation of the depthwise kernels (conv2d_depthwise_impl.h): 8 floats per vector.
#include "engine/kernels/conv2d_depthwise.h"
#include "engine/kernels/simd_vec.h"

namespace omniloc::kernels {
namespace {
struct VecAvx2 : VecOpsAvx2 {
  // The fused expansion's register tile (channels x vectors of pixels) and channels per work item.
  static constexpr int expand_channels = 4, expand_vectors = 2, expand_block = 16;
  static constexpr int grouped_vectors = 2;
  // The fused kernel's projection: the direct pointwise kernel's register tile (conv2d_pointwise_*.cpp).
  static constexpr int pointwise_rows = 6, pointwise_vectors = 2;
  static void deinterleave2(reg a, reg b, reg& even, reg& odd) {
    // Within each 128-bit lane: [a0 a2 b0 b2] / [a1 a3 b1 b3]; then put the lanes' 64-bit halves in order.
    const __m256 e = _mm256_shuffle_ps(a, b, _MM_SHUFFLE(2, 0, 2, 0));
    const __m256 o = _mm256_shuffle_ps(a, b, _MM_SHUFFLE(3, 1, 3, 1));
    even = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(e), _MM_SHUFFLE(3, 1, 2, 0)));
    odd = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(o), _MM_SHUFFLE(3, 1, 2, 0)));
  }
  static void deinterleave2(const float* src, float* even, float* odd) {
    reg e, o;
    deinterleave2(_mm256_loadu_ps(src), _mm256_loadu_ps(src + 8), e, o);
    _mm256_storeu_ps(even, e);
    _mm256_storeu_ps(odd, o);
  }
  static void interleave2(const float* even, const float* odd, float* dst) {
    const __m256 e = _mm256_loadu_ps(even), o = _mm256_loadu_ps(odd);
    // Within each 128-bit lane: [e0 o0 e1 o1] / [e2 o2 e3 o3] (lane 1: e4.. / e6..); then put the lanes in order.
    const __m256 lo = _mm256_unpacklo_ps(e, o), hi = _mm256_unpackhi_ps(e, o);
    _mm256_storeu_ps(dst, _mm256_permute2f128_ps(lo, hi, 0x20));
    _mm256_storeu_ps(dst + 8, _mm256_permute2f128_ps(lo, hi, 0x31));
  }
  static float hsum(reg a) {
    __m128 s = _mm_add_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps(a, 1));
    s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    s = _mm_add_ss(s, _mm_movehdup_ps(s));
    return _mm_cvtss_f32(s);
  }
};
}  // namespace
}  // namespace omniloc::kernels

#include "engine/kernels/conv2d_depthwise_impl.h"
#include "engine/kernels/conv2d_depthwise_backward_impl.h"
#include "engine/kernels/conv2d_grouped_impl.h"
#include "engine/kernels/conv2d_expand_depthwise_impl.h"

namespace omniloc::kernels {
DepthwiseKernels depthwise_kernels_avx2() {
  return {depthwise_detail::forward<VecAvx2>, depthwise_detail::backward_input<VecAvx2>,
          depthwise_detail::backward_weight<VecAvx2>, depthwise_detail::grouped_forward<VecAvx2>,
          depthwise_detail::grouped_backward_input<VecAvx2>, depthwise_detail::grouped_backward_weight<VecAvx2>};
}
ExpandDepthwiseFn expand_depthwise_avx2() { return expand_depthwise_detail::forward<VecAvx2>; }
}  // namespace omniloc::kernels
