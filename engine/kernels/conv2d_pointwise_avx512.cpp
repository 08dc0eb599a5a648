// AVX-512 instantiation of the direct pointwise kernel (conv2d_pointwise_impl.h): 16 floats per vector, tiles of
// 6 channels x 4 vectors (24 accumulators, 4 column vectors and a broadcast of the 32 registers).
#include <immintrin.h>

#include "engine/kernels/conv2d_pointwise.h"

namespace omniloc::kernels {
namespace {
struct VecAvx512 {
  using reg = __m512;
  static constexpr int64_t width = 16;
  static constexpr int pointwise_rows = 6, pointwise_vectors = 4;
  static reg zero() { return _mm512_setzero_ps(); }
  static reg set1(float v) { return _mm512_set1_ps(v); }
  static reg loadu(const float* p) { return _mm512_loadu_ps(p); }
  static void storeu(float* p, reg v) { _mm512_storeu_ps(p, v); }
  static reg fmadd(reg a, reg b, reg c) { return _mm512_fmadd_ps(a, b, c); }
  static reg add(reg a, reg b) { return _mm512_add_ps(a, b); }
  static reg mul(reg a, reg b) { return _mm512_mul_ps(a, b); }
  static reg div(reg a, reg b) { return _mm512_div_ps(a, b); }
  static reg max(reg a, reg b) { return _mm512_max_ps(a, b); }
  static reg min(reg a, reg b) { return _mm512_min_ps(a, b); }
};
}  // namespace
}  // namespace omniloc::kernels

#include "engine/kernels/conv2d_pointwise_impl.h"

namespace omniloc::kernels {
PointwiseDirectFn pointwise_direct_avx512() { return pointwise_detail::forward<VecAvx512>; }
}  // namespace omniloc::kernels
