// Internal to the SGEMM: the contract between the ISA-neutral driver (gemm.cpp: blocking, packing,
// threading) and the register-tiled micro-kernels (gemm_scalar.cpp, gemm_avx2.cpp, gemm_avx512.cpp).
//
// Packed layouts (BLIS/GotoBLAS): an A micro-panel is kc steps of MR consecutive values (column p of an
// MR-row slab of op(A)), a B micro-panel is kc steps of NR consecutive values (row p of an NR-column slab of
// op(B)); edges are zero-padded, so a micro-kernel always runs a full MR x NR tile and only its store is
// clipped to mr x nr.
#pragma once

#include <cstdint>

#include "engine/kernels/gemm.h"

namespace omniloc::kernels::gemm_detail {

// What a micro-kernel does with its MR x NR accumulator tile `acc` when writing C:
//   C = act(alpha*acc + beta*C + row_bias[i] + col_bias[j] + residual[i * ldr + j]); beta == 0 never reads C.
// For all but the last K block the driver passes beta = 1 (accumulate), no bias and no activation.
struct TileStore {
  float alpha = 1.0f;
  float beta = 0.0f;
  const float* row_bias = nullptr;  // already offset to the tile's first row
  const float* col_bias = nullptr;  // already offset to the tile's first column
  const float* residual = nullptr;  // already offset to the tile's first element; rows ldr apart
  int64_t ldr = 0;
  bool relu = false;
};

// The store of the tile whose first element is C[i0][j0], for the K block starting at pc: the caller's beta on
// the first block and 1 (accumulate) after it; the epilogue on the last block only. Shared by the FP32 and BF16
// drivers. (Anonymous namespace, as store_one below: no ISA translation unit's copy can be linked for another.)
namespace {
inline TileStore tile_store(const GemmEpilogue& e, float alpha, float beta, int64_t pc, bool last_k, int64_t i0,
                            int64_t j0) {
  TileStore s;
  s.alpha = alpha;
  s.beta = pc == 0 ? beta : 1.0f;
  if (last_k) {
    if (e.row_bias) s.row_bias = e.row_bias + i0;
    if (e.col_bias) s.col_bias = e.col_bias + j0;
    if (e.residual) {
      s.residual = e.residual + i0 * e.ldr + j0;
      s.ldr = e.ldr;
    }
    s.relu = e.activation == GemmActivation::Relu;
  }
  return s;
}
}  // namespace

using MicroKernelFn = void (*)(int64_t kc, const float* a_panel, const float* b_panel, float* c, int64_t ldc,
                               int mr, int nr, const TileStore& store);

// KC is the largest K block (K is cut into equal blocks no longer than it); MC follows from KC so the A block
// MC x KC stays near a_block_bytes (in L2); NC bounds the packed B panel KC x NC (in L3).
struct BlockSizes {
  int64_t a_block_bytes, kc, nc;
};

struct MicroKernel {
  int mr, nr;
  BlockSizes blocks;
  MicroKernelFn run;
};

const MicroKernel& scalar_micro_kernel();
const MicroKernel& avx2_micro_kernel();
const MicroKernel& avx512_micro_kernel();

// Shared by every micro-kernel's clipped store: the scalar epilogue of one C element. In an anonymous namespace
// so each ISA's translation unit keeps its own copy (the linker must not pick an AVX-512 build of it for the
// scalar path).
namespace {
inline float store_one(const TileStore& s, float acc, float old_c, int i, int j) {
  float v = s.alpha * acc;
  if (s.beta != 0.0f) v += s.beta * old_c;
  if (s.row_bias) v += s.row_bias[i];
  if (s.col_bias) v += s.col_bias[j];
  if (s.residual) v += s.residual[i * s.ldr + j];
  if (s.relu && v < 0.0f) v = 0.0f;  // NaN stays NaN, as torch.relu
  return v;
}
}  // namespace

}  // namespace omniloc::kernels::gemm_detail
