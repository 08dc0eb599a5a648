// Scalar instantiation of the direct pointwise kernel (conv2d_pointwise_impl.h), and the ISA dispatch.
#include "engine/kernels/conv2d_pointwise.h"

#include "engine/kernels/cpu_features.h"

namespace omniloc::kernels {
namespace {
struct VecScalar {
  using reg = float;
  static constexpr int64_t width = 1;
  static constexpr int pointwise_rows = 4, pointwise_vectors = 4;
  static reg zero() { return 0.0f; }
  static reg set1(float v) { return v; }
  static reg loadu(const float* p) { return *p; }
  static void storeu(float* p, reg v) { *p = v; }
  static reg fmadd(reg a, reg b, reg c) { return a * b + c; }
  static reg add(reg a, reg b) { return a + b; }
  static reg mul(reg a, reg b) { return a * b; }
  static reg div(reg a, reg b) { return a / b; }
  static reg max(reg a, reg b) { return a > b ? a : b; }
  static reg min(reg a, reg b) { return a < b ? a : b; }
};
}  // namespace
}  // namespace omniloc::kernels

#include "engine/kernels/conv2d_pointwise_impl.h"

namespace omniloc::kernels {

PointwiseDirectFn pointwise_direct_scalar() { return pointwise_detail::forward<VecScalar>; }

bool pointwise_direct_pays(const ConvGeometry& g) {
  return g.is_pointwise() && g.in_channels <= kPointwiseDirectMaxK;
}

void pointwise_direct_forward(const PointwiseDirectArgs& a) {
  switch (active_isa()) {
    case Isa::Avx512: return pointwise_direct_avx512()(a);
    case Isa::Avx2: return pointwise_direct_avx2()(a);
    case Isa::Scalar: break;
  }
  pointwise_direct_scalar()(a);
}

}  // namespace omniloc::kernels
