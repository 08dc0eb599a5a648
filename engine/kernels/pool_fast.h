// Inference fast paths of the pooling kernels; pool.h keeps the references (and the training path with argmax).
//
//   max_pool2d_forward_fast   y of max_pool2d_forward, bit for bit, without the argmax: for inference (no
//                             gradient wanted). Separable: each input row's horizontal window maxima first
//                             (vectorised along W for stride 1 and 2, every kernel width), then the maxima of those
//                             over each window's rows (vectorised for any stride). It is identical to the
//                             reference, not merely close: one step max(best, v) = (v > best || isnan(v)) ? v :
//                             best, taken in row-major window order, is what the reference does; a row's maximum
//                             is its first maximal element and the vertical step keeps the first maximal row, so
//                             ties (-0 vs +0) resolve to the same element, and a NaN (the last one in window order)
//                             wins as in PyTorch. Padding is -inf, which never changes a window's result.
//   max_pool2d_forward_argmax_fast   max_pool2d_forward, y and argmax bit for bit (the training forward): the
//                             windows inside the plane vectorised across output columns (stride_w 1 or 2), each
//                             lane taking the reference's steps in its order and keeping the index with the value;
//                             the border windows (padding) and other strides by the reference's own window loop.
//   global_avg_pool2d_fast    adaptive_avg_pool2d to 1x1 (squeeze-excitation, every backbone's head): the plane's
//                             mean with a vectorised sum (4 vectors of float lanes, i.e. 64 or 32 partial sums,
//                             instead of the reference's one running sum: a different rounding, in general a smaller
//                             error; equal to the reference whenever the sums are exact, e.g. on small integers).
#pragma once

#include <cstdint>

#include "engine/kernels/pool.h"

namespace omniloc::kernels {

void max_pool2d_forward_fast(const PoolGeometry& g, const float* x, float* y);
void max_pool2d_forward_argmax_fast(const PoolGeometry& g, const float* x, float* y, int32_t* argmax);
void global_avg_pool2d_fast(const PoolGeometry& g, const float* x, float* y);  // needs g.out_h == g.out_w == 1

// The per-ISA whole-vector bodies (pool_fast_avx2.cpp, pool_fast_avx512.cpp). `n` is a multiple of
// pool_vector_floats (the driver pads its rows), except for plane_sum which returns the sum of its first
// n / width * width values and leaves the tail to the caller.
namespace pool_detail {

constexpr int64_t kVectorFloats = 16;  // rows are padded to a multiple of this (the widest vector)

// Each is the vector form of the reference's step max_step(best, v) = (v > best || isnan(v)) ? v : best.
struct PoolKernels {
  // acc[i] = max_step(acc[i], row[i]), i < n (the vertical step of the other strides' planes)
  void (*accumulate_max)(float* acc, const float* row, int64_t n);
  // A whole plane for stride_w 1 or 2 (pool_simd.h's max_pool_plane, with its row maxima).
  void (*max_pool_plane)(const PoolGeometry& g, const float* in, float* out, int64_t width, int64_t padded_len,
                         float* scratch);
  // sum of x[0 .. n / width * width); *done = that count
  float (*plane_sum)(const float* x, int64_t n, int64_t* done);
  // Outputs [ow0, ow1) of row oh of plane `in` with their argmax, ow1 - ow0 a multiple of kVectorFloats, every
  // window inside the plane and every read (the windows' elements, stride 2 one float further) inside it too.
  void (*max_argmax_run)(const PoolGeometry& g, const float* in, int64_t oh, int64_t ow0, int64_t ow1, float* y,
                         int32_t* argmax);
};

const PoolKernels& avx2_pool_kernels();
const PoolKernels& avx512_pool_kernels();

}  // namespace pool_detail
}  // namespace omniloc::kernels
