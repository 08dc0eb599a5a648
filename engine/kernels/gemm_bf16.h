// BF16 GEMM for inference: A (the weights) rounded to bfloat16 once when packed, B rounded to bfloat16 as its
// panels are packed, products accumulated in FP32. On a CPU with AVX512_BF16 the micro-kernel is VDPBF16PS
// (two multiply-adds per FP32 lane per instruction, so twice the FMA rate); elsewhere a plain loop computes
// the same sums (slow, for tests and portability).
//
// The entry point is the packed-A path of gemm.h: pack_a(shape, a, Precision::Bf16) packs A in bfloat16 pairs,
// and sgemm_packed_a() on such a PackedA runs this file's driver; the epilogue (bias, residual, ReLU) is the
// FP32 one. Convolutions pack with packing_precision(), so setting it to Bf16 before a model packs its layers
// (the CLI's --precision bf16) runs every GEMM-based convolution in BF16.
//
// Packed layouts: a BF16 A micro-panel is ceil(kc/2) steps of MR uint32, each (A[i][p] | A[i][p+1] << 16) in
// bfloat16; a B micro-panel is ceil(kc/2) steps of NR uint32 (B[p][j] | B[p+1][j] << 16). An odd kc is padded
// with a zero element. docs/gemm.md "BF16" has the figures.
#pragma once

#include <cstdint>
#include <cstring>
#include <optional>
#include <string>

#include "engine/kernels/gemm.h"

namespace omniloc::kernels {

// float -> bfloat16 bits, rounding to nearest even (as VCVTNEPS2BF16); NaN stays a quiet NaN.
inline uint16_t float_to_bf16(float x) {
  uint32_t u;
  std::memcpy(&u, &x, 4);
  if ((u & 0x7fffffffu) > 0x7f800000u) return static_cast<uint16_t>((u >> 16) | 0x40);
  u += 0x7fffu + ((u >> 16) & 1u);
  return static_cast<uint16_t>(u >> 16);
}
inline float bf16_to_float(uint16_t h) {
  const uint32_t u = uint32_t{h} << 16;
  float x;
  std::memcpy(&x, &u, 4);
  return x;
}
inline float round_to_bf16(float x) { return bf16_to_float(float_to_bf16(x)); }

// True if the CPU runs VDPBF16PS (AVX512_BF16 with the AVX-512 state enabled by the OS).
bool bf16_hardware();

// The precision convolutions pack their weights with (pack_conv_weights): Fp32 unless set, or unless the
// environment says OMNILOC_PRECISION=bf16. Set it before the model packs (packing happens once per layer, at
// the first inference call or when the model is prepared for inference).
Precision packing_precision();
void set_packing_precision(Precision p);
std::optional<Precision> parse_precision(const std::string& name);  // fp32, bf16

// RAII switch for tests.
class ScopedPackingPrecision {
 public:
  explicit ScopedPackingPrecision(Precision p) : previous_(packing_precision()) { set_packing_precision(p); }
  ~ScopedPackingPrecision() { set_packing_precision(previous_); }

 private:
  Precision previous_;
};

// The oracle: gemm_reference on the bfloat16-rounded operands, accumulated in T.
template <class T>
void gemm_bf16_reference(const GemmShape& s, T alpha, const float* a, const float* b, T beta, T* c) {
  for (int64_t i = 0; i < s.m; ++i)
    for (int64_t j = 0; j < s.n; ++j) {
      T acc = T(0);
      for (int64_t p = 0; p < s.k; ++p) {
        const float av = s.trans_a ? a[p * s.lda + i] : a[i * s.lda + p];
        const float bv = s.trans_b ? b[j * s.ldb + p] : b[p * s.ldb + j];
        acc += T(round_to_bf16(av)) * T(round_to_bf16(bv));
      }
      T& out = c[i * s.ldc + j];
      out = (beta == T(0) ? T(0) : beta * out) + alpha * acc;
    }
}

namespace gemm_bf16_detail {
// Called by gemm.cpp for a PackedA of Precision::Bf16 (arguments already checked there).
PackedA pack_a_bf16(const PackAShape& shape, const float* a);
void sgemm_packed_a_bf16(const PackedA& a, int64_t n, const BPanelSource& b, float alpha, float beta, float* c,
                         int64_t ldc, const GemmEpilogue& epilogue);
void sgemm_packed_a_bf16(const PackedA& a, const PackedGemmShape& s, float alpha, const float* b, float beta,
                         float* c, const GemmEpilogue& epilogue);
}  // namespace gemm_bf16_detail

}  // namespace omniloc::kernels
