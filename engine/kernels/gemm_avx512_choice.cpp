// The AVX-512 SGEMM kernel choice (gemm_avx512_choice.h). Compiled with the baseline flags, not AVX-512 ones:
// benchmarks may set it on any CPU.
#include "engine/kernels/gemm_avx512_choice.h"

#include <atomic>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>

namespace omniloc::kernels::gemm_detail {
namespace {

Avx512SgemmKernel from_environment() {
  const char* env = std::getenv("OMNILOC_SGEMM_KERNEL");
  if (!env || !*env || std::strcmp(env, "asm") == 0) return Avx512SgemmKernel::Asm;
  if (std::strcmp(env, "asm-embedded") == 0) return Avx512SgemmKernel::AsmEmbedded;
  if (std::strcmp(env, "intrinsics") == 0) return Avx512SgemmKernel::Intrinsics;
  throw std::invalid_argument(std::string("OMNILOC_SGEMM_KERNEL='") + env +
                              "': expected asm, asm-embedded or intrinsics");
}

std::atomic<int>& choice() {
  static std::atomic<int> c{static_cast<int>(from_environment())};
  return c;
}

}  // namespace

const char* avx512_sgemm_kernel_name(Avx512SgemmKernel kernel) {
  switch (kernel) {
    case Avx512SgemmKernel::Asm: return "asm";
    case Avx512SgemmKernel::AsmEmbedded: return "asm-embedded";
    case Avx512SgemmKernel::Intrinsics: return "intrinsics";
  }
  return "?";
}

Avx512SgemmKernel avx512_sgemm_kernel() { return static_cast<Avx512SgemmKernel>(choice().load(std::memory_order_relaxed)); }

void set_avx512_sgemm_kernel(Avx512SgemmKernel kernel) {
  choice().store(static_cast<int>(kernel), std::memory_order_relaxed);
}

const MicroKernel& avx512_micro_kernel() { return avx512_micro_kernel_variant(avx512_sgemm_kernel()); }

}  // namespace omniloc::kernels::gemm_detail
