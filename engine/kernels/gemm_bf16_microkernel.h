// Internal to the BF16 GEMM: the contract between its driver (gemm_bf16.cpp) and its micro-kernels
// (gemm_bf16.cpp's plain loop, gemm_bf16_avx512.cpp's VDPBF16PS). Both use one tile shape, so a BF16 PackedA
// runs on either. Layouts: gemm_bf16.h.
#pragma once

#include <cstdint>

#include "engine/kernels/gemm_microkernel.h"

namespace omniloc::kernels::gemm_bf16_detail {

constexpr int kMr = 14, kNr = 32;

// C tile (mr x nr of an MR x NR tile) = store(sum over kp pairs of A pair x B pair), A and B micro-panels in
// the pair layout; `silu`: SiLU (silu_simd.h) after the store's other terms (GemmActivation::Silu on the last K
// block, which the FP32 drivers' TileStore does not carry).
using Bf16MicroKernelFn = void (*)(int64_t kp, const uint32_t* a_panel, const uint32_t* b_panel, float* c,
                                   int64_t ldc, int mr, int nr, const gemm_detail::TileStore& store, bool silu);
// One FP32 B micro-panel (kc x NR, row p at p * NR) into the pair layout (ceil(kc / 2) x NR uint32).
using Bf16ConvertFn = void (*)(const float* src, int64_t kc, uint32_t* dst);
// The same straight from a row-major matrix: kc rows `ld` apart, `live` (<= NR) columns, the rest zero.
using Bf16ConvertRowsFn = void (*)(const float* src, int64_t ld, int64_t kc, int live, uint32_t* dst);

struct Bf16MicroKernel {
  Bf16MicroKernelFn run;
  Bf16ConvertFn convert_b;
  Bf16ConvertRowsFn convert_rows;
};

const Bf16MicroKernel& bf16_plain_micro_kernel();
const Bf16MicroKernel& bf16_avx512_micro_kernel();

// For a driver with its own blocking (the BF16 Winograd, conv2d_winograd_bf16.cpp): the kernel a BF16 PackedA
// runs on, and its pair panels if they were cut as one K block (k <= 1024: the MR-row panel of rows r.. at
// + r * ceil(k / 2)), else null.
const Bf16MicroKernel& bf16_micro_kernel_for(const PackedA& a);
const uint32_t* bf16_single_block_panels(const PackedA& a);

}  // namespace omniloc::kernels::gemm_bf16_detail
