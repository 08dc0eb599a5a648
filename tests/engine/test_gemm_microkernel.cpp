// The FP32 AVX-512 micro-kernels (inline-asm K loop, its embedded-broadcast form and the intrinsics kernel)
// called directly, one 14 x 32 tile at a time, against gemm_reference<float> on the unpacked panels plus the
// epilogue written out here. Inputs are small integers (-4..4), so every product and partial sum is exact in
// float and any summation order must EQUAL the reference: tolerance zero. Every kc from 1 to 40 and some
// long odd ones (so the asm's 4-step blocks and its 1..3-step remainder are all run), every live size
// mr 1..14 x nr 1..32 (at some depths; a sample of them at the rest), alpha 1 / beta 0 (on a NaN-filled C,
// which must not leak), alpha 1 / beta 1 and alpha -2 / beta 1, with and without each epilogue term; C's elements outside the live mr x nr block and past each row must keep their sentinel.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemm_avx512_choice.h"
#include "engine/kernels/gemm_microkernel.h"
#include "engine/random.h"

namespace omniloc::kernels::gemm_detail {
namespace {

constexpr int kMr = 14, kNr = 32;
constexpr int64_t kLdc = kNr + 5, kLdr = kNr + 3;
constexpr float kSentinel = 777.25f;

struct AlignedFree {
  void operator()(float* p) const { std::free(p); }
};
using AlignedFloats = std::unique_ptr<float[], AlignedFree>;

AlignedFloats aligned_floats(size_t n) {
  const size_t bytes = (n * sizeof(float) + 63) / 64 * 64;
  return AlignedFloats(static_cast<float*>(std::aligned_alloc(64, bytes)));
}

float small_int(Rng& rng) { return float(rng.uniform_int(9) - 4); }

// The epilogue terms one call applies (bit 0 row bias, 1 column bias, 2 residual, 3 relu).
// Each of the asm's own stores (none, row bias, row bias + relu, with C = or C +=) and the stack-tile
// fallbacks (relu alone, column bias, residual, all of them).
constexpr int kEpilogueModes[] = {0, 1, 1 | 8, 8, 2, 4, 15, 6 | 8};
// (alpha, beta): the asm stores need alpha 1 and beta 0 or 1; alpha -2 with beta 1 takes the fallback.
constexpr float kAlphaBeta[][2] = {{1.0f, 0.0f}, {1.0f, 1.0f}, {-2.0f, 1.0f}};
// Every live size mr x nr for these depths (each kc % 4 and the long ones); for the others the full tile
// and a few clipped ones, which is enough for the K loop and keeps the test ~1 s per variant.
bool every_live_size(int64_t kc) { return kc <= 5 || kc == 7 || kc == 38 || kc > 40; }

std::vector<Avx512SgemmKernel> variants_this_cpu_runs() {
  if (best_supported_isa() != Isa::Avx512) return {};
  return {Avx512SgemmKernel::Asm, Avx512SgemmKernel::AsmEmbedded, Avx512SgemmKernel::Intrinsics};
}

class Avx512MicroKernel : public ::testing::TestWithParam<Avx512SgemmKernel> {};
GTEST_ALLOW_UNINSTANTIATED_PARAMETERIZED_TEST(Avx512MicroKernel);

TEST_P(Avx512MicroKernel, EveryDepthAndLiveSizeMatchesReferenceExactly) {
  const MicroKernel& mk = avx512_micro_kernel_variant(GetParam());
  ASSERT_EQ(mk.mr, kMr);
  ASSERT_EQ(mk.nr, kNr);
  Rng rng(21);
  std::vector<int64_t> depths;
  for (int64_t kc = 1; kc <= 40; ++kc) depths.push_back(kc);
  for (int64_t kc : {97, 255, 513, 1023}) depths.push_back(kc);

  std::vector<float> row_bias(kMr), col_bias(kNr), residual(kMr * kLdr), c_old(kMr * kLdc);
  for (int64_t kc : depths) {
    // Unpacked A (14 x kc) and B (kc x 32), and their micro-panels (column p of A, row p of B at step p).
    std::vector<float> a(kMr * kc), b(kc * kNr);
    for (float& v : a) v = small_int(rng);
    for (float& v : b) v = small_int(rng);
    AlignedFloats a_panel = aligned_floats(kMr * kc), b_panel = aligned_floats(kc * kNr);
    for (int64_t p = 0; p < kc; ++p) {
      for (int i = 0; i < kMr; ++i) a_panel[p * kMr + i] = a[i * kc + p];
      for (int j = 0; j < kNr; ++j) b_panel[p * kNr + j] = b[p * kNr + j];
    }
    std::vector<float> product(kMr * kNr);
    gemm_reference<float>(GemmShape{kMr, kNr, kc, false, false, kc, kNr, kNr}, 1.0f, a.data(), b.data(), 0.0f,
                          product.data());
    for (float& v : row_bias) v = small_int(rng);
    for (float& v : col_bias) v = small_int(rng);
    for (float& v : residual) v = small_int(rng);
    for (float& v : c_old) v = small_int(rng);

    for (const auto& alpha_beta : kAlphaBeta)
      for (int mode : kEpilogueModes) {
        const float beta = alpha_beta[1];
        TileStore s;
        s.alpha = alpha_beta[0];
        s.beta = beta;
        if (mode & 1) s.row_bias = row_bias.data();
        if (mode & 2) s.col_bias = col_bias.data();
        if (mode & 4) {
          s.residual = residual.data();
          s.ldr = kLdr;
        }
        s.relu = (mode & 8) != 0;
        for (int mr = 1; mr <= kMr; ++mr)
          for (int nr = 1; nr <= kNr; ++nr) {
            const bool sampled = (mr == kMr || mr == 1 || mr == 13) && (nr == kNr || nr == 1 || nr == 17 || nr == 31);
            if (!every_live_size(kc) && !sampled) continue;
            std::vector<float> c(kMr * kLdc, kSentinel);
            for (int i = 0; i < mr; ++i)
              for (int j = 0; j < nr; ++j)
                c[i * kLdc + j] = beta == 0.0f ? std::numeric_limits<float>::quiet_NaN() : c_old[i * kLdc + j];
            mk.run(kc, a_panel.get(), b_panel.get(), c.data(), kLdc, mr, nr, s);
            for (int i = 0; i < kMr; ++i)
              for (int j = 0; j < kLdc; ++j) {
                float want = kSentinel;
                if (i < mr && j < nr) {
                  want = s.alpha * product[i * kNr + j];
                  if (beta != 0.0f) want += beta * c_old[i * kLdc + j];
                  if (s.row_bias) want += row_bias[i];
                  if (s.col_bias) want += col_bias[j];
                  if (s.residual) want += residual[i * kLdr + j];
                  if (s.relu && want < 0.0f) want = 0.0f;
                }
                ASSERT_EQ(c[i * kLdc + j], want)
                    << avx512_sgemm_kernel_name(GetParam()) << " kc " << kc << " mr " << mr << " nr " << nr
                    << " beta " << beta << " epilogue mode " << mode << " at (" << i << ", " << j << ")";
              }
          }
      }
  }
}

// The driver through each variant (set_avx512_sgemm_kernel): a product with several K blocks, M and N blocks
// and edge tiles, and an epilogue, equal to the reference on integers.
TEST_P(Avx512MicroKernel, SgemmThroughVariantMatchesReferenceExactly) {
  const Avx512SgemmKernel previous = avx512_sgemm_kernel();
  set_avx512_sgemm_kernel(GetParam());
  ScopedIsa isa(Isa::Avx512);
  Rng rng(22);
  const int64_t m = 201, n = 1100, k = 1300;  // K = 2 blocks of 656, N > NC, ragged tiles in M and N
  std::vector<float> a(m * k), b(k * n), bias(m), c(m * n), want(m * n);
  for (float& v : a) v = small_int(rng);
  for (float& v : b) v = small_int(rng);
  for (float& v : bias) v = small_int(rng);
  for (float& v : c) v = small_int(rng);
  want = c;
  const GemmShape shape{m, n, k, false, false, k, n, n};
  gemm_reference<float>(shape, 1.0f, a.data(), b.data(), 1.0f, want.data());
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = 0; j < n; ++j) want[i * n + j] = std::max(0.0f, want[i * n + j] + bias[i]);
  sgemm(shape, 1.0f, a.data(), b.data(), 1.0f, c.data(),
        GemmEpilogue{.row_bias = bias.data(), .activation = GemmActivation::Relu});
  set_avx512_sgemm_kernel(previous);
  for (int64_t i = 0; i < m * n; ++i) ASSERT_EQ(c[i], want[i]) << "element " << i;
}

INSTANTIATE_TEST_SUITE_P(Variants, Avx512MicroKernel, ::testing::ValuesIn(variants_this_cpu_runs()),
                         [](const ::testing::TestParamInfo<Avx512SgemmKernel>& info) {
                           std::string name = avx512_sgemm_kernel_name(info.param);
                           for (char& ch : name)
                             if (ch == '-') ch = '_';
                           return name;
                         });

}  // namespace
}  // namespace omniloc::kernels::gemm_detail
