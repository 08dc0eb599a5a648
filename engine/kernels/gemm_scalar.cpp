// The portable micro-kernel: plain loops over a small MR x NR tile, no intrinsics. It runs where neither AVX2
// nor AVX-512 is available and is the baseline the SIMD kernels are measured against (gemm_reference stays
// the oracle).
#include "engine/kernels/gemm_microkernel.h"

namespace omniloc::kernels::gemm_detail {
namespace {

constexpr int kMr = 4, kNr = 8;

void scalar_tile(int64_t kc, const float* a, const float* b, float* c, int64_t ldc, int mr, int nr,
                 const TileStore& store) {
  float acc[kMr][kNr] = {};
  for (int64_t p = 0; p < kc; ++p) {
    for (int i = 0; i < kMr; ++i)
      for (int j = 0; j < kNr; ++j) acc[i][j] += a[i] * b[j];
    a += kMr;
    b += kNr;
  }
  for (int i = 0; i < mr; ++i)
    for (int j = 0; j < nr; ++j) {
      float& out = c[i * ldc + j];
      out = store_one(store, acc[i][j], store.beta != 0.0f ? out : 0.0f, i, j);
    }
}

}  // namespace

const MicroKernel& scalar_micro_kernel() {
  static const MicroKernel k{kMr, kNr, BlockSizes{.a_block_bytes = 256 << 10, .kc = 512, .nc = 4096}, scalar_tile};
  return k;
}

}  // namespace omniloc::kernels::gemm_detail
