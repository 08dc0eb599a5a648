// Matrix-vector products: the sgemm problems with m == 1 or n == 1 (a Linear layer at batch 1, a 1x1 conv on a
// [N, C, 1, 1] squeeze-excitation input, their gradients). The packed GEMM wastes most of its register tile on
// them (13 of 14 rows of the AVX-512 14x32 tile for m == 1) and re-packs the matrix on every call; a GEMV reads
// the matrix once, straight from memory, and is bound by memory bandwidth instead.
//
// sgemv_if_vector() is the entry point sgemm() calls first: same arguments, same result definition
//   C = act(alpha * op(A) op(B) + beta * C + row_bias[i] + col_bias[j] + residual[i * ldr + j])
// (beta == 0 never reads C)
// and it returns false, doing nothing, for anything that is not a well-formed vector problem with K > 0
// (m and n both > 1, an empty problem, K == 0, a null operand or a too-small leading dimension), so the
// general path runs and reports errors in its own words.
//
// Every vector problem is one of two forms over a matrix M with row stride ld:
//   dot   out[r] = sum_p M[r * ld + p] * x[p]     (the matrix rows are contiguous along K: W x for W [out, K])
//   axpy  out[j] = sum_p M[p * ld + j] * x[p]     (the matrix rows run along the outputs: x^T W for W [K, out])
//     m == 1, trans_b:   dot  over B (rows = outputs j),   x = op(A) row
//     m == 1, !trans_b:  axpy over B,                      x = op(A) row
//     n == 1, !trans_a:  dot  over A (rows = outputs i),   x = op(B) column
//     n == 1, trans_a:   axpy over A,                      x = op(B) column
// The per-ISA kernels compute the raw sums for a block of outputs; the epilogue (alpha, beta, biases, ReLU) is
// applied by the driver in gemv.cpp, in the order the GEMM's epilogue uses. OpenMP splits the outputs into
// blocks when the matrix is big enough to pay for waking the other threads.
#pragma once

#include <cstdint>

#include "engine/kernels/gemm.h"

namespace omniloc::kernels {

// C = act(alpha * op(A) op(B) + beta * C + biases + residual) when m == 1 or n == 1 (see above); false when not
// handled.
bool sgemv_if_vector(const GemmShape& s, float alpha, const float* a, const float* b, float beta, float* c,
                     const GemmEpilogue& epilogue);

namespace gemv_detail {

// The raw sums of `count` outputs, written to out[0 .. count). x is contiguous (the driver gathers a strided
// vector first), k >= 1.
//   dot:  out[r] = sum_p rows[r * ld + p] * x[p]
//   axpy: out[j] = sum_p mat[p * ld + j] * x[p]
using DotFn = void (*)(const float* rows, int64_t ld, int64_t count, const float* x, int64_t k, float* out);
using AxpyFn = void (*)(const float* mat, int64_t ld, int64_t count, const float* x, int64_t k, float* out);
//   panel: out[i] += sum_p panel[p * mr + i] * x[p], i < mr (one kc x mr panel of a packed A; accumulates)
using PanelFn = void (*)(const float* panel, int64_t mr, const float* x, int64_t kc, float* out);

struct GemvKernels {
  DotFn dot;
  AxpyFn axpy;
  PanelFn panel;
};

const GemvKernels& scalar_gemv_kernels();
const GemvKernels& avx2_gemv_kernels();
const GemvKernels& avx512_gemv_kernels();

// The plain loops (also the scalar ISA's kernels): the sums in order p = 0, 1, ..., k-1.
template <class T>
void dot_reference(const T* rows, int64_t ld, int64_t count, const T* x, int64_t k, T* out) {
  for (int64_t r = 0; r < count; ++r) {
    T acc = T(0);
    for (int64_t p = 0; p < k; ++p) acc += rows[r * ld + p] * x[p];
    out[r] = acc;
  }
}

template <class T>
void axpy_reference(const T* mat, int64_t ld, int64_t count, const T* x, int64_t k, T* out) {
  for (int64_t j = 0; j < count; ++j) out[j] = T(0);
  for (int64_t p = 0; p < k; ++p)
    for (int64_t j = 0; j < count; ++j) out[j] += mat[p * ld + j] * x[p];
}

template <class T>
void panel_reference(const T* panel, int64_t mr, const T* x, int64_t kc, T* out) {
  for (int64_t i = 0; i < mr; ++i) {
    T acc = T(0);
    for (int64_t p = 0; p < kc; ++p) acc += panel[p * mr + i] * x[p];
    out[i] += acc;
  }
}

}  // namespace gemv_detail

// The n == 1 product over an FP32 packed A's panels, where the plain matrix is gone (an inference-only model's
// 1x1 conv on a squeeze-excitation vector): the panels are read once, in order, as the dot form reads a plain
// matrix, instead of feeding a GEMM tile that would be 31 of 32 columns padding. `panels` in gemm.h's layout for
// [m, k] with row panels of mr and K blocks of kc (PackedALayout); x[p] = b[p * b_stride]; C's column has
// stride ldc. Same result definition as sgemv_if_vector (the ReLU the only activation).
struct PackedPanelsView {
  const float* panels = nullptr;
  int64_t m = 0, k = 0, mr = 0, kc = 0;
};
void sgemv_packed_panels(const PackedPanelsView& a, const float* b, int64_t b_stride, float alpha, float beta,
                         float* c, int64_t ldc, const GemmEpilogue& epilogue);

}  // namespace omniloc::kernels
