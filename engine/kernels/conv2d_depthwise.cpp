// Scalar instantiation of the depthwise kernels (conv2d_depthwise_impl.h): one float per "vector".
#include "engine/kernels/conv2d_depthwise.h"

namespace omniloc::kernels {
namespace {
struct VecScalar {
  using reg = float;
  static constexpr int grouped_vectors = 4;
  static constexpr int64_t width = 1;
  static reg zero() { return 0.0f; }
  static reg set1(float v) { return v; }
  static reg loadu(const float* p) { return *p; }
  static void storeu(float* p, reg v) { *p = v; }
  static reg fmadd(reg a, reg b, reg c) { return a * b + c; }
  static reg add(reg a, reg b) { return a + b; }
  static reg mul(reg a, reg b) { return a * b; }
  static reg div(reg a, reg b) { return a / b; }
  static reg min(reg a, reg b) { return a < b ? a : b; }
  static reg max(reg a, reg b) { return a > b ? a : b; }
  static float hsum(reg a) { return a; }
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

namespace omniloc::kernels {
DepthwiseKernels depthwise_kernels_scalar() {
  return {depthwise_detail::forward<VecScalar>, depthwise_detail::backward_input<VecScalar>,
          depthwise_detail::backward_weight<VecScalar>, depthwise_detail::grouped_forward<VecScalar>,
          depthwise_detail::grouped_backward_input<VecScalar>, depthwise_detail::grouped_backward_weight<VecScalar>};
}
}  // namespace omniloc::kernels
