// AVX2 + FMA instantiation of the direct pointwise kernel (conv2d_pointwise_impl.h): 8 floats per vector, tiles
// of 6 channels x 2 vectors (12 accumulators, 2 column vectors and a broadcast of the 16 registers).
#include "engine/kernels/conv2d_pointwise.h"
#include "engine/kernels/simd_vec.h"

namespace omniloc::kernels {
namespace {
struct VecAvx2 : VecOpsAvx2 {
  static constexpr int pointwise_rows = 6, pointwise_vectors = 2;
};
}  // namespace
}  // namespace omniloc::kernels

#include "engine/kernels/conv2d_pointwise_impl.h"

namespace omniloc::kernels {
PointwiseDirectFn pointwise_direct_avx2() { return pointwise_detail::forward<VecAvx2>; }
}  // namespace omniloc::kernels
