// AVX2 + FMA instantiation of the direct pointwise kernel (conv2d_pointwise_impl.h): 8 floats per vector, tiles
// of 6 channels x 2 vectors (12 accumulators, 2 column vectors and a broadcast of the 16 registers).
#include <immintrin.h>

#include "engine/kernels/conv2d_pointwise.h"

namespace omniloc::kernels {
namespace {
struct VecAvx2 {
  using reg = __m256;
  static constexpr int64_t width = 8;
  static constexpr int pointwise_rows = 6, pointwise_vectors = 2;
  static reg zero() { return _mm256_setzero_ps(); }
  static reg set1(float v) { return _mm256_set1_ps(v); }
  static reg loadu(const float* p) { return _mm256_loadu_ps(p); }
  static void storeu(float* p, reg v) { _mm256_storeu_ps(p, v); }
  static reg fmadd(reg a, reg b, reg c) { return _mm256_fmadd_ps(a, b, c); }
  static reg add(reg a, reg b) { return _mm256_add_ps(a, b); }
  static reg mul(reg a, reg b) { return _mm256_mul_ps(a, b); }
  static reg div(reg a, reg b) { return _mm256_div_ps(a, b); }
  static reg max(reg a, reg b) { return _mm256_max_ps(a, b); }
  static reg min(reg a, reg b) { return _mm256_min_ps(a, b); }
};
}  // namespace
}  // namespace omniloc::kernels

#include "engine/kernels/conv2d_pointwise_impl.h"

namespace omniloc::kernels {
PointwiseDirectFn pointwise_direct_avx2() { return pointwise_detail::forward<VecAvx2>; }
}  // namespace omniloc::kernels
