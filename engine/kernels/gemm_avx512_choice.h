// Which FP32 AVX-512 micro-kernel avx512_micro_kernel() hands the SGEMM driver: the inline-assembly K loop
// (the default) or the original intrinsics one, kept as the A/B reference for benchmarks and as a fallback.
// Both use the same 14 x 32 tile, packed layouts and block sizes, so a PackedA runs on either.
#pragma once

#include "engine/kernels/gemm_microkernel.h"

namespace omniloc::kernels::gemm_detail {

enum class Avx512SgemmKernel {
  Asm,         // K loop in GCC inline asm, A broadcast by VBROADCASTSS (gemm_avx512.cpp)
  AsmEmbedded, // the same with the broadcast folded into the FMA (VFMADD231PS mem{1to16})
  Intrinsics,  // the compiler-scheduled intrinsics kernel
};

const char* avx512_sgemm_kernel_name(Avx512SgemmKernel kernel);

// The current choice: OMNILOC_SGEMM_KERNEL=asm|asm-embedded|intrinsics read at the first call, else Asm.
Avx512SgemmKernel avx512_sgemm_kernel();
// Benchmarks switch it between calls (not while an sgemm is running on another thread).
void set_avx512_sgemm_kernel(Avx512SgemmKernel kernel);

// The kernel of that variant (compiled with AVX-512 flags: call it only when the CPU has AVX-512).
const MicroKernel& avx512_micro_kernel_variant(Avx512SgemmKernel kernel);

}  // namespace omniloc::kernels::gemm_detail
