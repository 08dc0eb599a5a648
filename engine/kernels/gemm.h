// Single-precision GEMM, row-major:  C[M,N] = alpha * op(A)[M,K] * op(B)[K,N] + beta * C
// op(A) is A, or A^T when trans_a (then A is stored [K, M] with leading dimension lda).
// sgemm() dispatches on kernels::active_isa() to a packed, cache-blocked, register-tiled kernel and
// threads over OpenMP (engine/threading.h). gemm_reference() is the plain triple loop, kept as the oracle.
//
// Beyond the plain call, two things the conv layers want (docs/gemm.md has the design and the figures):
//   * an epilogue applied while C is still in registers: C = act(alpha*op(A)op(B) + beta*C + bias), with a
//     per-row bias (conv: one per output channel, A = W[Cout, Cin*kh*kw]) or a per-column bias (linear layer
//     Y[batch, out] = X * W^T: one per output feature), and activation none or relu;
//   * a pre-packed A operand: pack_a() once (e.g. conv weights at load time), then sgemm_packed_a() for every
//     image, skipping the A packing.
//       PackedA w = pack_a({.m = cout, .k = cin * 9, .lda = cin * 9}, weights);
//       sgemm_packed_a(w, {.n = hw, .ldb = hw, .ldc = hw}, 1.0f, cols, 0.0f, out, {.row_bias = bias});
// beta == 0 means "C is output only": its old contents are never read (NaN there does not propagate).
// sgemm may be called from inside the caller's own OpenMP parallel region: it then runs on that one thread.
#pragma once

#include <algorithm>
#include <cstdint>
#include <memory>

#include "engine/kernels/cpu_features.h"

namespace omniloc::kernels {

struct GemmShape {
  int64_t m = 0, n = 0, k = 0;
  bool trans_a = false, trans_b = false;
  int64_t lda = 0, ldb = 0, ldc = 0;  // leading dimensions, in elements
};

void sgemm(const GemmShape& s, float alpha, const float* a, const float* b, float beta, float* c);

// Silu (v / (1 + exp(-v)), silu_simd.h) is fused by the BF16 driver only (a Precision::Bf16 PackedA in
// sgemm_packed_a); the FP32 drivers take None and Relu (their AVX-512 asm store knows only those). Callers with
// FP32 operands apply SiLU after the GEMM (kernels::conv2d does).
enum class GemmActivation { None, Relu, Silu };

// Applied in this order after alpha*AB + beta*C: + row_bias[i], + col_bias[j], + residual[i * ldr + j], then
// the activation (a ResNet block's "conv3 + BN, + identity, ReLU" in one pass over C).
struct GemmEpilogue {
  const float* row_bias = nullptr;  // [M] or null
  const float* col_bias = nullptr;  // [N] or null
  const float* residual = nullptr;  // [M, N] with leading dimension ldr, or null; may not alias C
  int64_t ldr = 0;
  GemmActivation activation = GemmActivation::None;
};

void sgemm(const GemmShape& s, float alpha, const float* a, const float* b, float beta, float* c,
           const GemmEpilogue& epilogue);

// The A operand, op(A)[M, K], packed once into the micro-kernel's panel order for the ISA active when
// pack_a() ran (sgemm_packed_a() then uses that ISA's kernel, whatever is active later). Immutable and cheap
// to copy (the panels are shared). Packed in Precision::Bf16, A is rounded to bfloat16 and sgemm_packed_a()
// rounds B too, accumulating in FP32 (engine/kernels/gemm_bf16.h).
enum class Precision { Fp32, Bf16 };
const char* precision_name(Precision p);

struct PackAShape {
  int64_t m = 0, k = 0;
  bool trans_a = false;  // A stored [K, M]
  int64_t lda = 0;
};

struct PackedALayout;

class PackedA {
 public:
  PackedA() = default;
  int64_t m() const { return m_; }
  int64_t k() const { return k_; }
  Isa isa() const { return isa_; }
  bool empty() const { return !panels_ && !bf16_panels_; }
  Precision precision() const { return bf16_panels_ ? Precision::Bf16 : Precision::Fp32; }

 private:
  friend PackedA pack_a(const PackAShape& shape, const float* a);
  friend PackedA packed_a_view(const PackedALayout& layout, const float* panels);
  friend struct PackedAAccess;
  friend struct PackedABf16Access;
  std::shared_ptr<const float> panels_;
  std::shared_ptr<const uint32_t> bf16_panels_;  // Precision::Bf16: pairs along K (gemm_bf16.h)
  int64_t m_ = 0, k_ = 0;
  int64_t kc_ = 0;  // K block the panels were cut with
  Isa isa_ = Isa::Scalar;
};

PackedA pack_a(const PackAShape& shape, const float* a);
PackedA pack_a(const PackAShape& shape, const float* a, Precision precision);
// FP32 packing into the caller's memory (at least pack_a_floats(shape) floats, for the active ISA), which must
// outlive every use of the PackedA: a training step's transient packs in the tensors' resident storage
// instead of freshly mapped pages the kernel must zero.
int64_t pack_a_floats(const PackAShape& shape);
PackedA pack_a_into(const PackAShape& shape, const float* a, float* buffer, int64_t buffer_floats);

// Where each element of an FP32 PackedA lives, for a producer that computes A straight into the panels (the
// Winograd driver makes U from the plain kernels at every forward): K blocks of kc (the last one shorter), each
// holding every mr-row panel of the whole (padded) M. Element (i, p) is at
// panel_offset(i / mr, p - p % kc) + (p % kc) * mr + i % mr; rows past m are padding the producer zeroes.
struct PackedALayout {
  int64_t m = 0, k = 0, mr = 0, kc = 0, m_padded = 0;
  Isa isa = Isa::Scalar;
  int64_t floats() const;  // the buffer size pack_a_floats gives for this shape
  // The first element of row panel r within the K block that starts at pc.
  int64_t panel_offset(int64_t r, int64_t pc) const { return pc * m_padded + r * mr * std::min(kc, k - pc); }
};
// The layout pack_a would use for an [m, k] A on `isa` (its micro-kernel's MR and K block).
PackedALayout packed_a_layout(int64_t m, int64_t k, Isa isa);
// A PackedA over panels the caller filled in that layout and keeps alive for every use (not owned, not copied).
PackedA packed_a_view(const PackedALayout& layout, const float* panels);

// The rest of the problem for a packed A: op(B)[K, N] and C[M, N] (M, K come from the PackedA).
struct PackedGemmShape {
  int64_t n = 0;
  bool trans_b = false;  // B stored [N, K]
  int64_t ldb = 0, ldc = 0;
};

void sgemm_packed_a(const PackedA& a, const PackedGemmShape& s, float alpha, const float* b, float beta, float* c,
                    const GemmEpilogue& epilogue = {});

// Rows [m_begin, m_end) of the same product, on the calling thread only (a caller that splits the rows between
// its own threads: the Winograd driver's output channels). C, B and the epilogue are addressed as for the whole
// product. m_begin must be a multiple of packed_a_row_panel(a) (m_end may be M); FP32 PackedA only.
void sgemm_packed_a_rows(const PackedA& a, int64_t m_begin, int64_t m_end, const PackedGemmShape& s, float alpha,
                         const float* b, float beta, float* c, const GemmEpilogue& epilogue = {});
// The row count of one packed A panel (the micro-kernel's MR for the PackedA's ISA and precision).
int64_t packed_a_row_panel(const PackedA& a);

// op(B) produced on demand instead of read from memory: the driver asks for one block of B panels at a time,
// where it would otherwise pack them from a matrix. Convolution uses it to gather the im2col panel of an image
// straight into the micro-kernel's panel order (no intermediate column matrix). pack() fills
// op(B)[p0 : p0+kc, j0 : j0+cols] as ceil(cols / nr) panels of kc x nr (element (p, j) of a panel at
// p * nr + j), zero-padded past the last column. It is called concurrently from the GEMM's threads, on
// disjoint blocks.
class BPanelSource {
 public:
  virtual ~BPanelSource() = default;
  virtual void pack(int64_t p0, int64_t kc, int64_t j0, int64_t cols, int nr, float* dst) const = 0;
};

// C[M, N] = alpha * A x op(B) + beta * C + epilogue, with A pre-packed and op(B) [K, N] from `b`.
void sgemm_packed_a(const PackedA& a, int64_t n, const BPanelSource& b, float alpha, float beta, float* c,
                    int64_t ldc, const GemmEpilogue& epilogue = {});

// Convenience: no transposes, tight leading dimensions.
inline void sgemm(int64_t m, int64_t n, int64_t k, const float* a, const float* b, float* c, float beta = 0.0f) {
  sgemm(GemmShape{m, n, k, false, false, k, n, n}, 1.0f, a, b, beta, c);
}

template <class T>
void gemm_reference(const GemmShape& s, T alpha, const T* a, const T* b, T beta, T* c) {
  for (int64_t i = 0; i < s.m; ++i) {
    for (int64_t j = 0; j < s.n; ++j) {
      T acc = T(0);
      for (int64_t p = 0; p < s.k; ++p) {
        const T av = s.trans_a ? a[p * s.lda + i] : a[i * s.lda + p];
        const T bv = s.trans_b ? b[j * s.ldb + p] : b[p * s.ldb + j];
        acc += av * bv;
      }
      T& out = c[i * s.ldc + j];
      out = (beta == T(0) ? T(0) : beta * out) + alpha * acc;
    }
  }
}

}  // namespace omniloc::kernels
