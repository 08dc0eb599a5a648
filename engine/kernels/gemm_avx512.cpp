// AVX-512 micro-kernel: a 14 x 32 tile of C in 28 zmm accumulators (14 rows x 2 vectors of 16 floats). Per
// step p: two loads of the B micro-panel row, 14 broadcasts of A, 28 FMAs. Partial tiles use masked loads and
// stores (masked-off lanes never fault, so no scratch tile is needed). 28 accumulators + 2 B registers + 1 broadcast fit the 32 zmm registers, and 28
// independent FMA chains cover Zen 5's 2 FMA pipes x 4-cycle latency several times over.
#include <immintrin.h>

#include "engine/kernels/gemm_store_avx512.h"

namespace omniloc::kernels::gemm_detail {
namespace avx512 {
namespace {

// 14 x 32 measured within noise of 6 x 64, 8 x 48 and 12 x 32 at 1024^3 (docs/gemm.md).
constexpr int kMr = 14, kNv = 2, kNr = 16 * kNv;

// An MR x (16*NV) tile: MR rows of NV zmm accumulators.
template <int MR, int NV>
void tile(int64_t kc, const float* a, const float* b, float* c, int64_t ldc, int mr, int nr, const TileStore& s) {
  constexpr int NR = 16 * NV;
  __m512 acc[MR][NV];
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i) {
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) acc[i][v] = _mm512_setzero_ps();
    // The C tile is only touched after the K loop: start its (strided, likely missing) lines now.
    _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc + NR - 1), _MM_HINT_T0);
  }
#pragma GCC unroll 2
  for (int64_t p = 0; p < kc; ++p) {
    // Both micro-panels stream from L2 with KC = 1024: 16 steps (~200 cycles) ahead hides its latency.
    _mm_prefetch(reinterpret_cast<const char*>(b + 16 * NR), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(a + 16 * MR), _MM_HINT_T0);
    __m512 bv[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) bv[v] = _mm512_load_ps(b + 16 * v);
#pragma GCC unroll 16
    for (int i = 0; i < MR; ++i) {
      const __m512 av = _mm512_set1_ps(a[i]);
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) acc[i][v] = _mm512_fmadd_ps(av, bv[v], acc[i][v]);
    }
    a += MR;
    b += NR;
  }
  store_tile_avx512<MR, NV>(acc, c, ldc, mr, nr, s);
}

}  // namespace
}  // namespace avx512

const MicroKernel& avx512_micro_kernel() {
  // K blocks up to 1024 deep (one pass over C for K <= 1024), A block ~768 KiB of the 1 MiB L2 (182 rows at
  // KC 1024), B micro-panel 1024 x 32 floats = 128 KiB from L2, B panel up to 4 MiB in L3 (docs/gemm.md).
  static const MicroKernel k{avx512::kMr, avx512::kNr,
                             BlockSizes{.a_block_bytes = 768 << 10, .kc = 1024, .nc = 1024},
                             avx512::tile<avx512::kMr, avx512::kNv>};
  return k;
}

}  // namespace omniloc::kernels::gemm_detail
