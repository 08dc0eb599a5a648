#include "engine/kernels/conv2d_im2col.h"

#include <omp.h>

#include <algorithm>
#include <cstring>

namespace omniloc::kernels {

namespace {
// The output columns ow whose input column ow * stride - pad + offset lies in [0, in_w): [lo, hi).
void valid_range(int64_t out_w, int64_t in_w, int64_t stride, int64_t pad, int64_t offset, int64_t* lo,
                 int64_t* hi) {
  // iw >= 0  <=>  ow >= ceil((pad - offset) / stride);  iw < in_w  <=>  ow <= floor((in_w - 1 + pad - offset) / stride)
  const int64_t a = pad - offset;
  int64_t l = a <= 0 ? 0 : (a + stride - 1) / stride;
  const int64_t b = in_w - 1 + pad - offset;
  int64_t h = b < 0 ? 0 : b / stride + 1;
  l = std::min(l, out_w);
  h = std::clamp(h, l, out_w);
  *lo = l;
  *hi = h;
}
}  // namespace

void im2col(const ConvGeometry& g, const float* x, float* col) {
  const int64_t ho = g.out_h(), wo = g.out_w(), kk = g.kernel_area();
  const int64_t rows = g.in_per_group() * kk;
  // Rows are independent; threads only when not already inside the caller's parallel region.
#pragma omp parallel for schedule(static) if (!omp_in_parallel() && rows * ho * wo > (1 << 16))
  for (int64_t r = 0; r < rows; ++r) {
    const int64_t c = r / kk, kh = (r % kk) / g.kernel_w, kw = r % g.kernel_w;
    const float* plane = x + c * g.in_h * g.in_w;
    float* out = col + r * ho * wo;
    int64_t lo, hi;
    valid_range(wo, g.in_w, g.stride_w, g.pad_w, kw * g.dilation_w, &lo, &hi);
    for (int64_t oh = 0; oh < ho; ++oh) {
      float* dst = out + oh * wo;
      const int64_t ih = oh * g.stride_h - g.pad_h + kh * g.dilation_h;
      if (ih < 0 || ih >= g.in_h) {
        std::memset(dst, 0, sizeof(float) * wo);
        continue;
      }
      // Input column of ow is ow * stride_w + base (indices, not pointers: base may be negative).
      const float* row = plane + ih * g.in_w;
      const int64_t base = kw * g.dilation_w - g.pad_w;
      for (int64_t ow = 0; ow < lo; ++ow) dst[ow] = 0.0f;
      if (g.stride_w == 1) {
        if (hi > lo) std::memcpy(dst + lo, row + lo + base, sizeof(float) * (hi - lo));
      } else {
        for (int64_t ow = lo; ow < hi; ++ow) dst[ow] = row[ow * g.stride_w + base];
      }
      for (int64_t ow = hi; ow < wo; ++ow) dst[ow] = 0.0f;
    }
  }
}

void col2im_add(const ConvGeometry& g, const float* col, float* grad_x) {
  const int64_t ho = g.out_h(), wo = g.out_w(), kk = g.kernel_area();
  const int64_t channels = g.in_per_group();
  // Each channel's taps scatter only into that channel's plane: thread over channels, no races.
#pragma omp parallel for schedule(static) if (!omp_in_parallel() && channels * kk * ho * wo > (1 << 16))
  for (int64_t c = 0; c < channels; ++c) {
    float* plane = grad_x + c * g.in_h * g.in_w;
    for (int64_t t = 0; t < kk; ++t) {
      const int64_t kh = t / g.kernel_w, kw = t % g.kernel_w;
      const float* in = col + (c * kk + t) * ho * wo;
      int64_t lo, hi;
      valid_range(wo, g.in_w, g.stride_w, g.pad_w, kw * g.dilation_w, &lo, &hi);
      for (int64_t oh = 0; oh < ho; ++oh) {
        const int64_t ih = oh * g.stride_h - g.pad_h + kh * g.dilation_h;
        if (ih < 0 || ih >= g.in_h) continue;
        float* row = plane + ih * g.in_w;
        const int64_t base = kw * g.dilation_w - g.pad_w;
        const float* src = in + oh * wo;
        if (g.stride_w == 1) {
          for (int64_t ow = lo; ow < hi; ++ow) row[ow + base] += src[ow];
        } else {
          for (int64_t ow = lo; ow < hi; ++ow) row[ow * g.stride_w + base] += src[ow];
        }
      }
    }
  }
}

}  // namespace omniloc::kernels
