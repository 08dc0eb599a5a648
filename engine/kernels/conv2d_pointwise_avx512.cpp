// AVX-512 instantiation of the direct pointwise kernel (conv2d_pointwise_impl.h): 16 floats per vector, tiles of
// 6 channels x 4 vectors (24 accumulators, 4 column vectors and a broadcast of the 32 registers).
#include "engine/kernels/conv2d_pointwise.h"
#include "engine/kernels/simd_vec.h"

namespace omniloc::kernels {
namespace {
struct VecAvx512 : VecOpsAvx512 {
  static constexpr int pointwise_rows = 6, pointwise_vectors = 4;
};
}  // namespace
}  // namespace omniloc::kernels

#include "engine/kernels/conv2d_pointwise_impl.h"

namespace omniloc::kernels {
PointwiseDirectFn pointwise_direct_avx512() { return pointwise_detail::forward<VecAvx512>; }
}  // namespace omniloc::kernels
