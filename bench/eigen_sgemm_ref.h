// Eigen's SGEMM as bench_gemm's reference, compiled once per ISA so the comparison is against Eigen's best on
// the CPU at hand: the baseline (SSE2, the project's flags), eigen_sgemm_ref_avx2.cpp (AVX2+FMA) and
// eigen_sgemm_ref_avx512.cpp (AVX-512), each built with that ISA's flags only (CMakeLists.txt omniloc_isa_flags).
// Row-major C[m x n] = A[m x k] * B[k x n] on `threads` OpenMP threads (Eigen::setNbThreads).
#pragma once

#include <cstdint>

#include "engine/kernels/cpu_features.h"

namespace omniloc::bench {

struct EigenSgemmArgs {
  int64_t m = 0, n = 0, k = 0;
  const float* a = nullptr;
  const float* b = nullptr;
  float* c = nullptr;
  int threads = 1;
};

void eigen_sgemm_baseline(const EigenSgemmArgs& args);
void eigen_sgemm_avx2(const EigenSgemmArgs& args);
void eigen_sgemm_avx512(const EigenSgemmArgs& args);

// The variant for an ISA (the caller checks that the CPU can run it).
inline void eigen_sgemm(kernels::Isa isa, const EigenSgemmArgs& args) {
  switch (isa) {
    case kernels::Isa::Avx512: return eigen_sgemm_avx512(args);
    case kernels::Isa::Avx2: return eigen_sgemm_avx2(args);
    case kernels::Isa::Scalar: return eigen_sgemm_baseline(args);
  }
}

}  // namespace omniloc::bench
