// Scalar instantiation of the depthwise kernels (conv2d_depthwise_impl.h): one float per "vector".
#include "engine/kernels/conv2d_depthwise.h"
#include "engine/kernels/simd_vec.h"

namespace omniloc::kernels {
namespace {
struct VecScalar : VecOpsScalar {
  // The fused expansion's register tile (channels x vectors of pixels) and channels per work item.
  static constexpr int expand_channels = 4, expand_vectors = 4, expand_block = 16;
  static constexpr int grouped_vectors = 4;
  // The fused kernel's projection: the direct pointwise kernel's register tile (conv2d_pointwise_*.cpp).
  static constexpr int pointwise_rows = 4, pointwise_vectors = 4;
  static float hsum(reg a) { return a; }
  static void deinterleave2(reg a, reg b, reg& even, reg& odd) {
    even = a;
    odd = b;
  }
  static void deinterleave2(const float* src, float* even, float* odd) {
    *even = src[0];
    *odd = src[1];
  }
  static void interleave2(const float* even, const float* odd, float* dst) {
    dst[0] = *even;
    dst[1] = *odd;
  }
};
}  // namespace
}  // namespace omniloc::kernels

#include "engine/kernels/conv2d_depthwise_impl.h"
#include "engine/kernels/conv2d_depthwise_backward_impl.h"
#include "engine/kernels/conv2d_grouped_impl.h"
#include "engine/kernels/conv2d_expand_depthwise_impl.h"

namespace omniloc::kernels {
DepthwiseKernels depthwise_kernels_scalar() {
  return {depthwise_detail::forward<VecScalar>, depthwise_detail::backward_input<VecScalar>,
          depthwise_detail::backward_weight<VecScalar>, depthwise_detail::grouped_forward<VecScalar>,
          depthwise_detail::grouped_backward_input<VecScalar>, depthwise_detail::grouped_backward_weight<VecScalar>};
}
ExpandDepthwiseFn expand_depthwise_scalar() { return expand_depthwise_detail::forward<VecScalar>; }
}  // namespace omniloc::kernels
