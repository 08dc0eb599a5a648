// Scalar instantiation of the direct pointwise kernel (conv2d_pointwise_impl.h), and the ISA dispatch.
#include "engine/kernels/conv2d_pointwise.h"
#include "engine/kernels/simd_vec.h"

#include "engine/kernels/cpu_features.h"

namespace omniloc::kernels {
namespace {
struct VecScalar : VecOpsScalar {
  static constexpr int pointwise_rows = 4, pointwise_vectors = 4;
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
