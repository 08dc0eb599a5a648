// The thin vector types the direct convolution kernels are written against (conv2d_depthwise_impl.h,
// conv2d_grouped_impl.h, conv2d_pointwise_impl.h): the plain per-lane operations of one ISA's float vector.
// Each kernel family derives its own V from these and adds its tile sizes and any extra operation (the
// depthwise kernels' horizontal sum and 2-way (de)interleave).
//
// Everything is in an anonymous namespace, and each ISA's struct exists only where that ISA's flags are on
// (__AVX2__ / __AVX512F__: the *_avx2.cpp and *_avx512.cpp translation units), so every translation unit has its
// own copy and the linker can never hand an AVX-512 instantiation to the scalar or AVX2 path.
#pragma once

#include <cstdint>

#if defined(__AVX2__) || defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace omniloc::kernels {
namespace {

struct VecOpsScalar {
  using reg = float;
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
};

#if defined(__AVX2__)
struct VecOpsAvx2 {
  using reg = __m256;
  static constexpr int64_t width = 8;
  static reg zero() { return _mm256_setzero_ps(); }
  static reg set1(float v) { return _mm256_set1_ps(v); }
  static reg loadu(const float* p) { return _mm256_loadu_ps(p); }
  static void storeu(float* p, reg v) { _mm256_storeu_ps(p, v); }
  static reg fmadd(reg a, reg b, reg c) { return _mm256_fmadd_ps(a, b, c); }
  static reg add(reg a, reg b) { return _mm256_add_ps(a, b); }
  static reg mul(reg a, reg b) { return _mm256_mul_ps(a, b); }
  static reg div(reg a, reg b) { return _mm256_div_ps(a, b); }
  static reg min(reg a, reg b) { return _mm256_min_ps(a, b); }
  static reg max(reg a, reg b) { return _mm256_max_ps(a, b); }
};
#endif

#if defined(__AVX512F__)
struct VecOpsAvx512 {
  using reg = __m512;
  static constexpr int64_t width = 16;
  static reg zero() { return _mm512_setzero_ps(); }
  static reg set1(float v) { return _mm512_set1_ps(v); }
  static reg loadu(const float* p) { return _mm512_loadu_ps(p); }
  static void storeu(float* p, reg v) { _mm512_storeu_ps(p, v); }
  static reg fmadd(reg a, reg b, reg c) { return _mm512_fmadd_ps(a, b, c); }
  static reg add(reg a, reg b) { return _mm512_add_ps(a, b); }
  static reg mul(reg a, reg b) { return _mm512_mul_ps(a, b); }
  static reg div(reg a, reg b) { return _mm512_div_ps(a, b); }
  static reg min(reg a, reg b) { return _mm512_min_ps(a, b); }
  static reg max(reg a, reg b) { return _mm512_max_ps(a, b); }
};
#endif

}  // namespace
}  // namespace omniloc::kernels
