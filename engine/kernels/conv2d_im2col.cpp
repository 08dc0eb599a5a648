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

void Im2colPanels::pack(int64_t p0, int64_t kc, int64_t j0, int64_t cols, int nr, float* dst) const {
  const ConvGeometry& g = g_;
  const int64_t wo = g.out_w(), kk = g.kernel_area();
  // A panel's nr output pixels run along output rows: cut them into per-row segments once, reuse for every p.
  struct Segment {
    int64_t oh, ow, len, offset;  // output row, first column, length, position in the panel row
  };
  Segment segments[64];
  // The valid output columns of each kernel column, once (integer divisions are dear in this inner loop).
  constexpr int kMaxKw = 16;
  int64_t lo_of[kMaxKw], hi_of[kMaxKw];
  const bool table = g.kernel_w <= kMaxKw;
  if (table)
    for (int64_t kw = 0; kw < g.kernel_w; ++kw)
      valid_range(wo, g.in_w, g.stride_w, g.pad_w, kw * g.dilation_w, &lo_of[kw], &hi_of[kw]);
  const int64_t c0 = p0 / kk, kh0 = (p0 % kk) / g.kernel_w, kw0 = p0 % g.kernel_w;
  for (int64_t q = j0; q < j0 + cols; q += nr, dst += static_cast<int64_t>(nr) * kc) {
    const int live = static_cast<int>(std::min<int64_t>(nr, j0 + cols - q));
    int count = 0;
    for (int64_t j = q, done = 0; done < live && count < 64;) {
      const int64_t oh = j / wo, ow = j % wo, len = std::min<int64_t>(live - done, wo - ow);
      segments[count++] = {oh, ow, len, done};
      j += len;
      done += len;
    }
    // p = (c * Kh + kh) * Kw + kw, walked with counters.
    int64_t c = c0, kh = kh0, kw = kw0;
    for (int64_t p = p0; p < p0 + kc; ++p) {
      const float* plane = x_ + c * g.in_h * g.in_w;
      int64_t lo, hi;
      if (table) {
        lo = lo_of[kw];
        hi = hi_of[kw];
      } else {
        valid_range(wo, g.in_w, g.stride_w, g.pad_w, kw * g.dilation_w, &lo, &hi);
      }
      const int64_t base = kw * g.dilation_w - g.pad_w, row_off = kh * g.dilation_h - g.pad_h;
      float* out = dst + (p - p0) * nr;
      for (int s = 0; s < count; ++s) {
        const Segment& seg = segments[s];
        float* o = out + seg.offset - seg.ow;  // o[ow] for ow in the segment
        const int64_t ih = seg.oh * g.stride_h + row_off, end = seg.ow + seg.len;
        if (ih < 0 || ih >= g.in_h) {
          for (int64_t ow = seg.ow; ow < end; ++ow) o[ow] = 0.0f;
          continue;
        }
        const float* row = plane + ih * g.in_w;
        const int64_t a = std::clamp(lo, seg.ow, end), b = std::clamp(hi, a, end);
        if (g.stride_w == 1 && a == seg.ow && b == end && seg.len == 32) {
          // The common case (a whole panel row inside the image, stride 1): a fixed-size copy the compiler
          // turns into a few vector moves, instead of three loops of unknown length.
          std::memcpy(o + a, row + base + a, 32 * sizeof(float));
          continue;
        }
        for (int64_t ow = seg.ow; ow < a; ++ow) o[ow] = 0.0f;
        if (g.stride_w == 1) {
          const float* src = row + base;
          for (int64_t ow = a; ow < b; ++ow) o[ow] = src[ow];
        } else {
          const int64_t sw = g.stride_w;
          for (int64_t ow = a; ow < b; ++ow) o[ow] = row[ow * sw + base];
        }
        for (int64_t ow = b; ow < end; ++ow) o[ow] = 0.0f;
      }
      for (int j = live; j < nr; ++j) out[j] = 0.0f;
      if (++kw == g.kernel_w) {
        kw = 0;
        if (++kh == g.kernel_h) {
          kh = 0;
          ++c;
        }
      }
    }
  }
}

}  // namespace omniloc::kernels
