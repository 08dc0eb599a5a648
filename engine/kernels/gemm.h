// Single-precision GEMM, row-major:  C[M,N] = alpha * op(A)[M,K] * op(B)[K,N] + beta * C
// op(A) is A, or A^T when trans_a (then A is stored [K, M] with leading dimension lda).
// sgemm() dispatches on kernels::active_isa() to a packed, cache-blocked, register-tiled kernel and
// threads over OpenMP (engine/threading.h). gemm_reference() is the plain triple loop, kept as the oracle.
#pragma once

#include <cstdint>

namespace omniloc::kernels {

struct GemmShape {
  int64_t m = 0, n = 0, k = 0;
  bool trans_a = false, trans_b = false;
  int64_t lda = 0, ldb = 0, ldc = 0;  // leading dimensions, in elements
};

void sgemm(const GemmShape& s, float alpha, const float* a, const float* b, float beta, float* c);

// Convenience: no transposes, tight leading dimensions.
inline void sgemm(int64_t m, int64_t n, int64_t k, const float* a, const float* b, float* c, float beta = 0.0f) {
  sgemm(GemmShape{m, n, k, false, false, k, n, n}, 1.0f, a, b, beta, c);
}

template <class T>
void gemm_reference(const GemmShape& s, T alpha, const T* a, const T* b, T beta, T* c) {
  for (int64_t i = 0; i < s.m; ++i) {
    for (int64_t j = 0; j < s.n; ++j) {
      T acc = T(0);
      for (int64_t p = 0; p < s.k; ++p) {
        const T av = s.trans_a ? a[p * s.lda + i] : a[i * s.lda + p];
        const T bv = s.trans_b ? b[j * s.ldb + p] : b[p * s.ldb + j];
        acc += av * bv;
      }
      T& out = c[i * s.ldc + j];
      out = (beta == T(0) ? T(0) : beta * out) + alpha * acc;
    }
  }
}

}  // namespace omniloc::kernels
