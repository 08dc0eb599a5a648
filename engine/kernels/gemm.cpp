// Dispatch for sgemm. The fast kernels live in gemm_avx2.cpp / gemm_avx512.cpp (their own ISA flags).
#include "engine/kernels/gemm.h"

#include <stdexcept>

#include "engine/kernels/cpu_features.h"

namespace omniloc::kernels {

void sgemm(const GemmShape& s, float alpha, const float* a, const float* b, float beta, float* c) {
  if (s.m < 0 || s.n < 0 || s.k < 0) throw std::invalid_argument("sgemm: negative dimension");
  if (s.m == 0 || s.n == 0) return;
  gemm_reference<float>(s, alpha, a, b, beta, c);
}

}  // namespace omniloc::kernels
