// AVX-512 micro-kernels: a 14 x 32 tile of C in 28 zmm accumulators (14 rows x 2 vectors of 16 floats). Per
// step p: two loads of the B micro-panel row, 14 broadcasts of A, 28 FMAs. 28 accumulators + 2 B registers +
// the broadcasts fit the 32 zmm registers, and 28 independent FMA chains cover Zen 5's 2 FMA pipes x 4-cycle
// latency several times over. Partial tiles run the full tile (the packed panels are zero-padded) and only
// their store is clipped, with masked loads and stores (masked-off lanes never fault).
//
// Two implementations of the same tile (gemm_avx512_choice.h selects one at run time):
//  * the K loop in GCC inline assembly (default). GCC 12 compiles the intrinsics loop below with ~15
//    register-to-register moves of accumulators per k step (it renames the 28 accumulators across the
//    unrolled iterations), which capped it at ~89 % of the FMA peak; in asm every accumulator lives in one
//    register for the whole loop, so a step is exactly 2 loads, 14 broadcasts (or none, with the broadcast
//    embedded in the FMA), 28 FMAs and 3 prefetches. The accumulators then go to a 64-byte-aligned stack
//    tile that the shared clipped/epilogue store (gemm_store_avx512.h) reads: 28 stores + 28 loads per tile,
//    store-forwarded, against 28 * kc FMAs.
//  * the intrinsics loop, kept as the A/B reference.
#include <immintrin.h>

#include "engine/kernels/gemm_avx512_choice.h"
#include "engine/kernels/gemm_store_avx512.h"

namespace omniloc::kernels::gemm_detail {
namespace avx512 {
namespace {

// 14 x 32 measured within noise of 6 x 64, 8 x 48 and 12 x 32 at 1024^3 (docs/gemm.md).
constexpr int kMr = 14, kNv = 2, kNr = 16 * kNv;

// The C tile is only touched after the K loop: start its (strided, likely missing) lines now.
inline void prefetch_c_tile(const float* c, int64_t ldc) {
#pragma GCC unroll 16
  for (int i = 0; i < kMr; ++i) {
    _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc + kNr - 1), _MM_HINT_T0);
  }
}

// ---- intrinsics kernel -------------------------------------------------------------------------------------

// An MR x (16*NV) tile: MR rows of NV zmm accumulators.
// A_STRIDE: floats per k step of the packed A panel (MR, or kMr when a short tile reads a full-height panel).
template <int MR, int NV, int A_STRIDE = MR>
void intrinsics_tile(int64_t kc, const float* a, const float* b, float* c, int64_t ldc, int mr, int nr,
                     const TileStore& s) {
  constexpr int NR = 16 * NV;
  __m512 acc[MR][NV];
#pragma GCC unroll 16
  for (int i = 0; i < MR; ++i)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) acc[i][v] = _mm512_setzero_ps();
  prefetch_c_tile(c, ldc);
#pragma GCC unroll 2
  for (int64_t p = 0; p < kc; ++p) {
    _mm_prefetch(reinterpret_cast<const char*>(b + 16 * NR), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(a + 16 * A_STRIDE), _MM_HINT_T0);
    __m512 bv[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) bv[v] = _mm512_load_ps(b + 16 * v);
#pragma GCC unroll 16
    for (int i = 0; i < MR; ++i) {
      const __m512 av = _mm512_set1_ps(a[i]);
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) acc[i][v] = _mm512_fmadd_ps(av, bv[v], acc[i][v]);
    }
    a += A_STRIDE;
    b += NR;
  }
  store_tile_avx512<MR, NV>(acc, c, ldc, mr, nr, s);
}

// A tile of at most 12 live rows (the last one of an M that is not a multiple of 14: 64 = 4 x 14 + 8, 128 =
// 9 x 14 + 2) runs only its rows rounded up to even, instead of all 14 of the zero-padded panel: an 8-row
// tile then costs 8/14 of a full one. The intrinsics loop is a few % slower per FMA than the asm one, which
// the saved rows outweigh from 13 rows down. One thread, A pre-packed, N 4096, K 576, CPU clock, quiet host:
// M = 64 1.08x, 128 1.05x, 256 1.03x, 24 1.06x, 40 (a 12-row tile) 1.01x.
constexpr int kShortTileMaxRows = 12;
using TileFn = void (*)(int64_t, const float*, const float*, float*, int64_t, int, int, const TileStore&);
inline TileFn short_tile(int mr) {
  static constexpr TileFn by_pairs[6] = {intrinsics_tile<2, kNv, kMr>, intrinsics_tile<4, kNv, kMr>,
                                         intrinsics_tile<6, kNv, kMr>, intrinsics_tile<8, kNv, kMr>,
                                         intrinsics_tile<10, kNv, kMr>, intrinsics_tile<12, kNv, kMr>};
  return by_pairs[(mr + 1) / 2 - 1];
}

// ---- inline-asm kernel -------------------------------------------------------------------------------------
// The whole K loop is one asm statement: GCC allows at most 30 asm operands and an in-out operand counts
// twice, so the 28 accumulators cannot be operands; they live in zmm0..zmm27 (row i: zmm(2i), zmm(2i+1)) from
// their zeroing to the store, zmm28/zmm29 hold the B row of the step and zmm30/zmm31 the A broadcasts
// (alternating, so consecutive rows do not wait on one register). Step s of an unrolled block reads A at
// s*56 + 4i and B at s*128 (+64) bytes past the block's pointers (GAS evaluates those displacement
// expressions). After the loop the common stores of a full tile (C = acc, C += acc, each optionally + row bias
// and ReLU: see asm_store_mode) are done in asm from the registers; any other tile goes to a 64-byte-aligned
// stack tile that the shared clipped/epilogue store (gemm_store_avx512.h) reads.

// Prefetch distances in bytes ahead of the current step: both micro-panels stream from L2 with KC = 1024;
// 8, 16, 24 and 32 steps measured the same at 1024^3 (docs/gemm.md), 16 kept as the intrinsics kernel has.
constexpr int kPrefetchA = 16 * kMr * 4, kPrefetchB = 16 * kNr * 4;

// Row i of step s: broadcast A[i] into zmm<bc>, two FMAs.
#define OMNILOC_ROW_BCAST(s, i, acc0, acc1, bc)                \
  "vbroadcastss " #s "*56+" #i "*4(%[a]), %%zmm" #bc "\n\t"     \
  "vfmadd231ps %%zmm28, %%zmm" #bc ", %%zmm" #acc0 "\n\t"       \
  "vfmadd231ps %%zmm29, %%zmm" #bc ", %%zmm" #acc1 "\n\t"
// The same with the broadcast embedded in each FMA's memory operand (two 4-byte loads instead of one).
#define OMNILOC_ROW_EMBED(s, i, acc0, acc1, bc)                              \
  "vfmadd231ps " #s "*56+" #i "*4(%[a])%{1to16%}, %%zmm28, %%zmm" #acc0 "\n\t" \
  "vfmadd231ps " #s "*56+" #i "*4(%[a])%{1to16%}, %%zmm29, %%zmm" #acc1 "\n\t"

// One k step: prefetch both B lines and one A line (A advances 56 < 64 bytes a step, so every line is
// touched), load the B row, 14 rows of FMAs.
#define OMNILOC_STEP(ROW, s)                                                                      \
  "prefetcht0 %c[pb]+" #s "*128(%[b])\n\t"                                                        \
  "vmovaps " #s "*128(%[b]), %%zmm28\n\t"                                                         \
  "vmovaps " #s "*128+64(%[b]), %%zmm29\n\t"                                                      \
  ROW(s, 0, 0, 1, 30) ROW(s, 1, 2, 3, 31) ROW(s, 2, 4, 5, 30) ROW(s, 3, 6, 7, 31)                 \
  "prefetcht0 %c[pb]+" #s "*128+64(%[b])\n\t"                                                     \
  ROW(s, 4, 8, 9, 30) ROW(s, 5, 10, 11, 31) ROW(s, 6, 12, 13, 30) ROW(s, 7, 14, 15, 31)           \
  "prefetcht0 %c[pa]+" #s "*56(%[a])\n\t"                                                         \
  ROW(s, 8, 16, 17, 30) ROW(s, 9, 18, 19, 31) ROW(s, 10, 20, 21, 30) ROW(s, 11, 22, 23, 31)       \
  ROW(s, 12, 24, 25, 30) ROW(s, 13, 26, 27, 31)

#define OMNILOC_ZERO2(r0, r1) "vpxord %%zmm" #r0 ", %%zmm" #r0 ", %%zmm" #r0 "\n\t" \
                              "vpxord %%zmm" #r1 ", %%zmm" #r1 ", %%zmm" #r1 "\n\t"
// Row (r0, r1) of the tile to the stack tile, to C, or added to C; then the next row of C.
#define OMNILOC_SAVE2(r0, r1) "vmovaps %%zmm" #r0 ", " #r0 "*64(%[acc])\n\t" \
                              "vmovaps %%zmm" #r1 ", " #r1 "*64(%[acc])\n\t"
#define OMNILOC_STORE2(r0, r1) "vmovups %%zmm" #r0 ", (%[c])\n\t" \
                               "vmovups %%zmm" #r1 ", 64(%[c])\n\t" \
                               "add %[ldc_bytes], %[c]\n\t"
#define OMNILOC_ADD2(r0, r1) "vaddps (%[c]), %%zmm" #r0 ", %%zmm" #r0 "\n\t"   \
                             "vmovups %%zmm" #r0 ", (%[c])\n\t"                 \
                             "vaddps 64(%[c]), %%zmm" #r1 ", %%zmm" #r1 "\n\t"  \
                             "vmovups %%zmm" #r1 ", 64(%[c])\n\t"               \
                             "add %[ldc_bytes], %[c]\n\t"
// Row (r0, r1) = row r0/2 with its bias (4 bytes per row: r0*2): C = [relu](acc [+ C] + row_bias[i]), the
// order of store_tile_avx512 (so the same bits); relu is max(0, v) with v as the second source, which keeps
// NaN and -0.0 as torch.relu does. zmm30 holds zero, zmm31 the bias.
#define OMNILOC_BIAS_ROW(r0, r1, ADD_C, RELU)                                  \
  "vbroadcastss " #r0 "*2(%[rb]), %%zmm31\n\t"                                 \
  ADD_C(r0, 0) ADD_C(r1, 64)                                                   \
  "vaddps %%zmm31, %%zmm" #r0 ", %%zmm" #r0 "\n\t"                              \
  "vaddps %%zmm31, %%zmm" #r1 ", %%zmm" #r1 "\n\t"                              \
  RELU(r0) RELU(r1)                                                            \
  "vmovups %%zmm" #r0 ", (%[c])\n\t"                                            \
  "vmovups %%zmm" #r1 ", 64(%[c])\n\t"                                          \
  "add %[ldc_bytes], %[c]\n\t"
#define OMNILOC_WITH_C(r, off) "vaddps " #off "(%[c]), %%zmm" #r ", %%zmm" #r "\n\t"
#define OMNILOC_NO_C(r, off)
#define OMNILOC_WITH_RELU(r) "vmaxps %%zmm" #r ", %%zmm30, %%zmm" #r "\n\t"
#define OMNILOC_NO_RELU(r)
#define OMNILOC_BIAS(r0, r1) OMNILOC_BIAS_ROW(r0, r1, OMNILOC_NO_C, OMNILOC_NO_RELU)
#define OMNILOC_BIAS_RELU(r0, r1) OMNILOC_BIAS_ROW(r0, r1, OMNILOC_NO_C, OMNILOC_WITH_RELU)
#define OMNILOC_ADD_BIAS(r0, r1) OMNILOC_BIAS_ROW(r0, r1, OMNILOC_WITH_C, OMNILOC_NO_RELU)
#define OMNILOC_ADD_BIAS_RELU(r0, r1) OMNILOC_BIAS_ROW(r0, r1, OMNILOC_WITH_C, OMNILOC_WITH_RELU)
#define OMNILOC_FOR_ACC_PAIRS(M)                                                                  \
  M(0, 1) M(2, 3) M(4, 5) M(6, 7) M(8, 9) M(10, 11) M(12, 13) M(14, 15) M(16, 17) M(18, 19)       \
  M(20, 21) M(22, 23) M(24, 25) M(26, 27)

// What the asm does with the finished tile.
enum StoreMode : int64_t {
  kStoreC = 0,          // C = acc
  kAddToC = 1,          // C += acc
  kToStackTile = 2,     // acc to the stack tile, for store_tile_avx512
  kBias = 3,            // C = acc + row_bias
  kBiasRelu = 4,        // C = relu(acc + row_bias)
  kAddBias = 5,         // C = acc + C + row_bias
  kAddBiasRelu = 6,     // C = relu(acc + C + row_bias)
};

// Zero the accumulators, kc / 4 unrolled blocks of 4 steps, kc % 4 single steps, then the store by mode.
#define OMNILOC_K_LOOP_ASM(ROW)                                                                   \
  asm volatile(OMNILOC_FOR_ACC_PAIRS(OMNILOC_ZERO2)                                                \
               "test %[blocks], %[blocks]\n\t"                                                     \
               "jz 2f\n\t"                                                                         \
               ".p2align 5\n"                                                                      \
               "1:\n\t"                                                                            \
               OMNILOC_STEP(ROW, 0) OMNILOC_STEP(ROW, 1) OMNILOC_STEP(ROW, 2) OMNILOC_STEP(ROW, 3) \
               "add $224, %[a]\n\t"                                                                \
               "add $512, %[b]\n\t"                                                                \
               "dec %[blocks]\n\t"                                                                 \
               "jnz 1b\n"                                                                          \
               "2:\n\t"                                                                            \
               "test %[rest], %[rest]\n\t"                                                         \
               "jz 4f\n"                                                                           \
               "3:\n\t"                                                                            \
               OMNILOC_STEP(ROW, 0)                                                                \
               "add $56, %[a]\n\t"                                                                 \
               "add $128, %[b]\n\t"                                                                \
               "dec %[rest]\n\t"                                                                   \
               "jnz 3b\n"                                                                          \
               "4:\n\t"                                                                            \
               "vpxord %%zmm30, %%zmm30, %%zmm30\n\t"                                              \
               "cmp $1, %[mode]\n\t"                                                               \
               "je 11f\n\t"                                                                        \
               "cmp $2, %[mode]\n\t"                                                               \
               "je 12f\n\t"                                                                        \
               "cmp $3, %[mode]\n\t"                                                               \
               "je 13f\n\t"                                                                        \
               "cmp $4, %[mode]\n\t"                                                               \
               "je 14f\n\t"                                                                        \
               "cmp $5, %[mode]\n\t"                                                               \
               "je 15f\n\t"                                                                        \
               "cmp $6, %[mode]\n\t"                                                               \
               "je 16f\n\t"                                                                        \
               OMNILOC_FOR_ACC_PAIRS(OMNILOC_STORE2) "jmp 19f\n"                                   \
               "11:\n\t" OMNILOC_FOR_ACC_PAIRS(OMNILOC_ADD2) "jmp 19f\n"                            \
               "12:\n\t" OMNILOC_FOR_ACC_PAIRS(OMNILOC_SAVE2) "jmp 19f\n"                           \
               "13:\n\t" OMNILOC_FOR_ACC_PAIRS(OMNILOC_BIAS) "jmp 19f\n"                            \
               "14:\n\t" OMNILOC_FOR_ACC_PAIRS(OMNILOC_BIAS_RELU) "jmp 19f\n"                       \
               "15:\n\t" OMNILOC_FOR_ACC_PAIRS(OMNILOC_ADD_BIAS) "jmp 19f\n"                        \
               "16:\n\t" OMNILOC_FOR_ACC_PAIRS(OMNILOC_ADD_BIAS_RELU)                              \
               "19:\n"                                                                             \
               : [a] "+r"(a), [b] "+r"(b), [blocks] "+r"(blocks), [rest] "+r"(rest), [c] "+r"(c)   \
               : [acc] "r"(acc), [ldc_bytes] "r"(ldc_bytes), [mode] "r"(mode), [rb] "r"(row_bias), \
                 [pa] "n"(kPrefetchA), [pb] "n"(kPrefetchB)                                        \
               : "cc", "memory", "zmm0", "zmm1", "zmm2", "zmm3", "zmm4", "zmm5", "zmm6", "zmm7",   \
                 "zmm8", "zmm9", "zmm10", "zmm11", "zmm12", "zmm13", "zmm14", "zmm15", "zmm16",    \
                 "zmm17", "zmm18", "zmm19", "zmm20", "zmm21", "zmm22", "zmm23", "zmm24", "zmm25",  \
                 "zmm26", "zmm27", "zmm28", "zmm29", "zmm30", "zmm31")

static_assert(kMr == 14 && kNr == 32, "the asm K loop hard-codes a 14 x 32 tile (56- and 128-byte steps)");
// asm_store_mode must know every epilogue field, or a tile with a new epilogue term would be stored plain.
// TileStore is an aggregate of 7 fields: if it accepts an 8th initializer, a field was added (even one that
// fits its padding, which a sizeof check would miss) and asm_store_mode has to test it.
struct AnyField {
  template <typename T>
  operator T() const;  // only named in unevaluated requires-expressions
};
template <typename T, typename... Fields>
constexpr bool aggregate_takes = requires { T{Fields{}...}; };
static_assert(aggregate_takes<TileStore, AnyField, AnyField, AnyField, AnyField, AnyField, AnyField, AnyField> &&
                  !aggregate_takes<TileStore, AnyField, AnyField, AnyField, AnyField, AnyField, AnyField, AnyField,
                                   AnyField>,
              "TileStore no longer has exactly 7 fields: update asm_store_mode's plain test in gemm_avx512.cpp");

// The asm stores a full tile itself when the store is C = [relu]((acc [+ C]) [+ row_bias]) with alpha 1 and
// beta 0 or 1, bit for bit what store_tile_avx512 computes then (1 * acc is exact, 1 * C + acc rounds once,
// as C + acc, then the bias, then relu): every K block but the last, plain products, and the last block of a
// conv with a folded-BN bias and ReLU. Column bias, residual, other alpha / beta and clipped tiles go through
// the stack tile. (relu without a bias also does: max(0, acc) alone is rare and keeps the modes few.)
inline StoreMode asm_store_mode(const TileStore& s, int mr, int nr) {
  if (mr != kMr || nr != kNr || s.alpha != 1.0f || (s.beta != 0.0f && s.beta != 1.0f) || s.col_bias ||
      s.residual)
    return kToStackTile;
  const bool add = s.beta != 0.0f;
  if (!s.row_bias) return s.relu ? kToStackTile : add ? kAddToC : kStoreC;
  if (add) return s.relu ? kAddBiasRelu : kAddBias;
  return s.relu ? kBiasRelu : kBias;
}

// The 14 x 32 product of kc steps of the packed A (kc x 14) and B (kc x 32, 64-byte aligned) panels, stored
// by mode: into c (rows ldc apart) or into acc (row-major, 64-byte aligned).
template <bool kEmbeddedBroadcast>
void asm_k_loop(int64_t kc, const float* a, const float* b, float* c, int64_t ldc, StoreMode mode,
                const float* row_bias, __m512 (&acc)[kMr][kNv]) {
  int64_t blocks = kc / 4, rest = kc % 4;
  const int64_t ldc_bytes = ldc * static_cast<int64_t>(sizeof(float));
  if constexpr (kEmbeddedBroadcast) OMNILOC_K_LOOP_ASM(OMNILOC_ROW_EMBED);
  else OMNILOC_K_LOOP_ASM(OMNILOC_ROW_BCAST);
}

#undef OMNILOC_K_LOOP_ASM
#undef OMNILOC_FOR_ACC_PAIRS
#undef OMNILOC_ADD_BIAS_RELU
#undef OMNILOC_ADD_BIAS
#undef OMNILOC_BIAS_RELU
#undef OMNILOC_BIAS
#undef OMNILOC_NO_RELU
#undef OMNILOC_WITH_RELU
#undef OMNILOC_NO_C
#undef OMNILOC_WITH_C
#undef OMNILOC_BIAS_ROW
#undef OMNILOC_ADD2
#undef OMNILOC_STORE2
#undef OMNILOC_SAVE2
#undef OMNILOC_ZERO2
#undef OMNILOC_STEP
#undef OMNILOC_ROW_EMBED
#undef OMNILOC_ROW_BCAST

template <bool kEmbeddedBroadcast>
void asm_tile(int64_t kc, const float* a, const float* b, float* c, int64_t ldc, int mr, int nr,
              const TileStore& s) {
  if (mr <= kShortTileMaxRows) return short_tile(mr)(kc, a, b, c, ldc, mr, nr, s);
  prefetch_c_tile(c, ldc);
  alignas(64) __m512 acc[kMr][kNv];
  const StoreMode mode = asm_store_mode(s, mr, nr);
  asm_k_loop<kEmbeddedBroadcast>(kc, a, b, c, ldc, mode, s.row_bias, acc);
  if (mode == kToStackTile) store_tile_avx512<kMr, kNv>(acc, c, ldc, mr, nr, s);
}

}  // namespace
}  // namespace avx512

const MicroKernel& avx512_micro_kernel_variant(Avx512SgemmKernel kernel) {
  // K blocks up to 1024 deep (one pass over C for K <= 1024), A block ~768 KiB of the 1 MiB L2 (182 rows at
  // KC 1024), B micro-panel 1024 x 32 floats = 128 KiB from L2, B panel up to 4 MiB in L3 (docs/gemm.md).
  constexpr BlockSizes kBlocks{.a_block_bytes = 768 << 10, .kc = 1024, .nc = 1024};
  static const MicroKernel asm_kernel{avx512::kMr, avx512::kNr, kBlocks, avx512::asm_tile<false>};
  static const MicroKernel embedded_kernel{avx512::kMr, avx512::kNr, kBlocks, avx512::asm_tile<true>};
  static const MicroKernel intrinsics_kernel{avx512::kMr, avx512::kNr, kBlocks,
                                             avx512::intrinsics_tile<avx512::kMr, avx512::kNv>};
  switch (kernel) {
    case Avx512SgemmKernel::AsmEmbedded: return embedded_kernel;
    case Avx512SgemmKernel::Intrinsics: return intrinsics_kernel;
    case Avx512SgemmKernel::Asm: break;
  }
  return asm_kernel;
}

}  // namespace omniloc::kernels::gemm_detail
