// The BF16 micro-kernels' tile (engine/kernels/gemm_bf16_microkernel.h) on its own: the AVX512_BF16 tile against
// the plain tile, the scalar reference of the same sums, for every store the drivers ask for (alpha, beta, row and
// column bias, residual, ReLU, each alone and together), full and clipped tiles, short and long K. Small integers
// (-8..8) make every product and partial sum exact in float, so the two must be EQUAL (SiLU is left to
// test_silu_fused.cpp: the vector and the scalar exp differ by design).
#include <gtest/gtest.h>

#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/gemm_bf16_microkernel.h"
#include "engine/random.h"

namespace omniloc::kernels {
namespace {

using gemm_bf16_detail::kMr;
using gemm_bf16_detail::kNr;
using gemm_detail::TileStore;

struct AlignedWords {
  explicit AlignedWords(int64_t n) : p(static_cast<uint32_t*>(std::aligned_alloc(64, (n * 4 + 63) / 64 * 64))) {}
  ~AlignedWords() { std::free(p); }
  uint32_t* p;
};

uint32_t small_pair(Rng& rng) {
  const uint32_t lo = float_to_bf16(float(rng.uniform_int(17) - 8)), hi = float_to_bf16(float(rng.uniform_int(17) - 8));
  return lo | hi << 16;
}

TEST(GemmBf16Tile, Avx512StoreEqualsThePlainTileForEveryEpilogue) {
  if (!bf16_hardware()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  const auto& fast = gemm_bf16_detail::bf16_avx512_micro_kernel();
  const auto& plain = gemm_bf16_detail::bf16_plain_micro_kernel();
  Rng rng(41);
  constexpr int64_t ldc = 40, ldr = 36;
  std::vector<float> row_bias(kMr), col_bias(kNr), residual(kMr * ldr), c0(kMr * ldc);
  for (float& v : row_bias) v = float(rng.uniform_int(9) - 4);
  for (float& v : col_bias) v = float(rng.uniform_int(9) - 4);
  for (float& v : residual) v = float(rng.uniform_int(9) - 4);
  for (float& v : c0) v = float(rng.uniform_int(9) - 4);
  for (int64_t kp : {1, 8, 16, 33}) {
    AlignedWords a(kp * kMr), b(kp * kNr);
    for (int64_t i = 0; i < kp * kMr; ++i) a.p[i] = small_pair(rng);
    for (int64_t i = 0; i < kp * kNr; ++i) b.p[i] = small_pair(rng);
    for (int terms = 0; terms < 64; ++terms) {
      TileStore s;
      s.alpha = terms & 1 ? 2.0f : 1.0f;
      s.beta = terms & 2 ? 0.5f : 0.0f;
      if (terms & 4) s.row_bias = row_bias.data();
      if (terms & 8) s.col_bias = col_bias.data();
      if (terms & 16) {
        s.residual = residual.data();
        s.ldr = ldr;
      }
      s.relu = (terms & 32) != 0;
      for (int mr : {kMr, 13, 9, 8, 5, 4, 1})  // the 14-, 8- and 4-row kernels, full and clipped
        for (int nr : {kNr, 17, 16, 1}) {
          std::vector<float> want = c0, got = c0;
          plain.run(kp, a.p, b.p, want.data(), ldc, mr, nr, s, false);
          fast.run(kp, a.p, b.p, got.data(), ldc, mr, nr, s, false);
          ASSERT_EQ(got, want) << "kp " << kp << " terms " << terms << " mr " << mr << " nr " << nr;
        }
    }
  }
}

}  // namespace
}  // namespace omniloc::kernels
