// Pooling kernels, templated on T so the same loops run in double for the gradient checks. They are plain
// loops over contiguous planes (one plane per OpenMP task): pooling is a small, memory-bound share of every
// backbone (the stem max-pools and one global average pool), so the reference is also the production path.
//
// Shapes: x [P, H, W] as P = N * C independent planes; outputs [P, Ho, Wo].
#pragma once

#include <omp.h>

#include <cmath>
#include <cstdint>
#include <limits>

namespace omniloc::kernels {

struct PoolGeometry {
  int64_t planes = 1, in_h = 1, in_w = 1, out_h = 1, out_w = 1;
  int64_t kernel_h = 1, kernel_w = 1, stride_h = 1, stride_w = 1, pad_h = 0, pad_w = 0;
};

// PyTorch's pooling_output_shape: floor (or ceil) of (in + 2 pad - kernel) / stride, plus one; in ceil mode
// the last window must start inside the input or the left padding, else it is dropped.
inline int64_t pool_output_size(int64_t in, int64_t kernel, int64_t stride, int64_t pad, bool ceil_mode) {
  const int64_t span = in + 2 * pad - kernel;
  int64_t out = (ceil_mode ? (span + stride - 1) / stride : span / stride) + 1;
  if (ceil_mode && (out - 1) * stride >= in + pad) --out;
  return out;
}

// Max over each window (padding counts as -inf, so it never wins); argmax gets the flat index ih * W + iw of
// the first maximum in row-major window order, as PyTorch; a NaN wins over every number (the last NaN of the
// window is the argmax), exactly as PyTorch's CPU kernel.
// One window of plane `in`: its maximum and argmax as above (the fast path's border windows run this too).
template <class T>
void max_pool_window(const PoolGeometry& g, const T* in, int64_t oh, int64_t ow, T* best_out, int32_t* argmax_out) {
  const int64_t h0 = oh * g.stride_h - g.pad_h, w0 = ow * g.stride_w - g.pad_w;
  T best = -std::numeric_limits<T>::infinity();
  int64_t best_i = -1;
  for (int64_t ih = h0 < 0 ? 0 : h0; ih < h0 + g.kernel_h && ih < g.in_h; ++ih)
    for (int64_t iw = w0 < 0 ? 0 : w0; iw < w0 + g.kernel_w && iw < g.in_w; ++iw) {
      const T v = in[ih * g.in_w + iw];
      if (best_i < 0 || v > best || std::isnan(v)) {
        best = v;
        best_i = ih * g.in_w + iw;
      }
    }
  *best_out = best;
  *argmax_out = static_cast<int32_t>(best_i);
}

template <class T>
void max_pool2d_forward(const PoolGeometry& g, const T* x, T* y, int32_t* argmax) {
#pragma omp parallel for schedule(static) if (!omp_in_parallel() && g.planes * g.out_h * g.out_w > (1 << 14))
  for (int64_t p = 0; p < g.planes; ++p) {
    const T* in = x + p * g.in_h * g.in_w;
    for (int64_t oh = 0; oh < g.out_h; ++oh)
      for (int64_t ow = 0; ow < g.out_w; ++ow) {
        const int64_t o = (p * g.out_h + oh) * g.out_w + ow;
        max_pool_window(g, in, oh, ow, &y[o], &argmax[o]);
      }
  }
}

// grad_x (overwritten) gets each grad_y at its window's argmax (summed where windows share it).
template <class T>
void max_pool2d_backward(const PoolGeometry& g, const T* grad_y, const int32_t* argmax, T* grad_x) {
#pragma omp parallel for schedule(static) if (!omp_in_parallel() && g.planes * g.in_h * g.in_w > (1 << 14))
  for (int64_t p = 0; p < g.planes; ++p) {
    T* gx = grad_x + p * g.in_h * g.in_w;
    for (int64_t i = 0; i < g.in_h * g.in_w; ++i) gx[i] = T(0);
    const int64_t base = p * g.out_h * g.out_w;
    for (int64_t o = 0; o < g.out_h * g.out_w; ++o)
      if (argmax[base + o] >= 0) gx[argmax[base + o]] += grad_y[base + o];
  }
}

// PyTorch's adaptive bins: [floor(i * in / out), ceil((i + 1) * in / out)).
inline int64_t adaptive_start(int64_t i, int64_t in, int64_t out) { return (i * in) / out; }
inline int64_t adaptive_end(int64_t i, int64_t in, int64_t out) { return ((i + 1) * in + out - 1) / out; }

template <class T>
void adaptive_avg_pool2d_forward(const PoolGeometry& g, const T* x, T* y) {
  // The bins' bounds once per call where they fit (AlexNet's 3x15 -> 6x6: its four divisions per output, for 256
  // planes, cost more than the sums), else computed in place.
  constexpr int64_t kBins = 64;
  int64_t h_bins[2 * kBins], w_bins[2 * kBins];
  const bool table = g.out_h <= kBins && g.out_w <= kBins;
  if (table) {
    for (int64_t o = 0; o < g.out_h; ++o)
      h_bins[2 * o] = adaptive_start(o, g.in_h, g.out_h), h_bins[2 * o + 1] = adaptive_end(o, g.in_h, g.out_h);
    for (int64_t o = 0; o < g.out_w; ++o)
      w_bins[2 * o] = adaptive_start(o, g.in_w, g.out_w), w_bins[2 * o + 1] = adaptive_end(o, g.in_w, g.out_w);
  }
  // Two threads from 8 K inputs: AlexNet's 256 x 3 x 15 took 30 us on one (small windows, a division each).
#pragma omp parallel for schedule(static) if (!omp_in_parallel() && g.planes * g.in_h * g.in_w > (1 << 13))
  for (int64_t p = 0; p < g.planes; ++p) {
    const T* in = x + p * g.in_h * g.in_w;
    for (int64_t oh = 0; oh < g.out_h; ++oh) {
      const int64_t h0 = table ? h_bins[2 * oh] : adaptive_start(oh, g.in_h, g.out_h);
      const int64_t h1 = table ? h_bins[2 * oh + 1] : adaptive_end(oh, g.in_h, g.out_h);
      for (int64_t ow = 0; ow < g.out_w; ++ow) {
        const int64_t w0 = table ? w_bins[2 * ow] : adaptive_start(ow, g.in_w, g.out_w);
        const int64_t w1 = table ? w_bins[2 * ow + 1] : adaptive_end(ow, g.in_w, g.out_w);
        T acc = T(0);
        for (int64_t ih = h0; ih < h1; ++ih)
          for (int64_t iw = w0; iw < w1; ++iw) acc += in[ih * g.in_w + iw];
        y[(p * g.out_h + oh) * g.out_w + ow] = acc / static_cast<T>((h1 - h0) * (w1 - w0));
      }
    }
  }
}

// grad_x (overwritten): each grad_y spread evenly over its bin (bins may overlap: contributions add).
template <class T>
void adaptive_avg_pool2d_backward(const PoolGeometry& g, const T* grad_y, T* grad_x) {
#pragma omp parallel for schedule(static) if (!omp_in_parallel() && g.planes * g.in_h * g.in_w > (1 << 15))
  for (int64_t p = 0; p < g.planes; ++p) {
    T* gx = grad_x + p * g.in_h * g.in_w;
    for (int64_t i = 0; i < g.in_h * g.in_w; ++i) gx[i] = T(0);
    for (int64_t oh = 0; oh < g.out_h; ++oh) {
      const int64_t h0 = adaptive_start(oh, g.in_h, g.out_h), h1 = adaptive_end(oh, g.in_h, g.out_h);
      for (int64_t ow = 0; ow < g.out_w; ++ow) {
        const int64_t w0 = adaptive_start(ow, g.in_w, g.out_w), w1 = adaptive_end(ow, g.in_w, g.out_w);
        const T share = grad_y[(p * g.out_h + oh) * g.out_w + ow] / static_cast<T>((h1 - h0) * (w1 - w0));
        for (int64_t ih = h0; ih < h1; ++ih)
          for (int64_t iw = w0; iw < w1; ++iw) gx[ih * g.in_w + iw] += share;
      }
    }
  }
}

}  // namespace omniloc::kernels
