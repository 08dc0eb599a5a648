#include "engine/kernels/conv2d_im2col.h"

#include <omp.h>

#include <algorithm>
#include <cstring>
#include <vector>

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

void im2col(const ConvGeometry& g, const float* x, float* col, int64_t col_ld) {
  const int64_t ho = g.out_h(), wo = g.out_w(), kk = g.kernel_area();
  const int64_t rows = g.in_per_group() * kk, ld = col_ld > 0 ? col_ld : ho * wo;
  // Rows are independent; threads only when not already inside the caller's parallel region.
#pragma omp parallel for schedule(static) if (!omp_in_parallel() && rows * ho * wo > (1 << 16))
  for (int64_t r = 0; r < rows; ++r) {
    const int64_t c = r / kk, kh = (r % kk) / g.kernel_w, kw = r % g.kernel_w;
    const float* plane = x + c * g.in_h * g.in_w;
    float* out = col + r * ld;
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

void col2im_add(const ConvGeometry& g, const float* col, float* grad_x, int64_t col_ld) {
  const int64_t ho = g.out_h(), wo = g.out_w(), kk = g.kernel_area(), ld = col_ld > 0 ? col_ld : ho * wo;
  const int64_t channels = g.in_per_group();
  // Each channel's taps scatter only into that channel's plane: thread over channels, no races.
#pragma omp parallel for schedule(static) if (!omp_in_parallel() && channels * kk * ho * wo > (1 << 16))
  for (int64_t c = 0; c < channels; ++c) {
    float* plane = grad_x + c * g.in_h * g.in_w;
    for (int64_t t = 0; t < kk; ++t) {
      const int64_t kh = t / g.kernel_w, kw = t % g.kernel_w;
      const float* in = col + (c * kk + t) * ld;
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

// Aligned to a cache line: where the linker happened to place it moved AlexNet's 11x11 stem (its gather loops
// run here) between 1.50 and 1.82 ms on one thread with no change to this file (session 14, after an unrelated
// edit to pool_fast.cpp).
__attribute__((aligned(64))) void Im2colPanels::pack(int64_t p0, int64_t kc, int64_t j0, int64_t cols, int nr,
                                                     float* dst) const {
  // The geometry in locals: the float stores below cannot alias them, so they stay in registers.
  const int64_t wo = g_.out_w(), kk = g_.kernel_area(), in_h = g_.in_h, in_w = g_.in_w, plane = in_h * in_w;
  const int64_t kernel_h = g_.kernel_h, kernel_w = g_.kernel_w, stride_h = g_.stride_h, stride_w = g_.stride_w;
  const int64_t pad_h = g_.pad_h, pad_w = g_.pad_w, dil_h = g_.dilation_h, dil_w = g_.dilation_w;
  const float* const x = x_;
  // A panel's nr output pixels run along output rows: cut them into per-row segments once, reuse for every p.
  struct Segment {
    int64_t oh, ow, len, offset;  // output row, first column, length, position in the panel row
  };
  Segment segments[64];
  // The valid output columns of each kernel column, once (integer divisions are dear in this inner loop).
  constexpr int kMaxKw = 16;
  int64_t lo_of[kMaxKw], hi_of[kMaxKw];
  const bool table = kernel_w <= kMaxKw;
  if (table)
    for (int64_t kw = 0; kw < kernel_w; ++kw)
      valid_range(wo, in_w, stride_w, pad_w, kw * dil_w, &lo_of[kw], &hi_of[kw]);
  const int64_t c0 = p0 / kk, kh0 = (p0 % kk) / kernel_w, kw0 = p0 % kernel_w;
  // Per row p of the block, what the one-row fast path needs: the input offset of (c, kh, kw) less the output
  // row's part, the input-row offset, and the valid output columns; computed once per call, used per panel.
  struct RowTap {
    int64_t offset, row_off, lo, hi, base;
  };
  thread_local std::vector<RowTap> tap_table;
  tap_table.resize(static_cast<size_t>(kc));
  RowTap* const taps = tap_table.data();
  {
    int64_t c = c0, kh = kh0, kw = kw0;
    for (int64_t p = 0; p < kc; ++p) {
      RowTap& t = taps[p];
      t.base = kw * dil_w - pad_w;
      t.row_off = kh * dil_h - pad_h;
      t.offset = c * plane + t.base;
      if (table) {
        t.lo = lo_of[kw];
        t.hi = hi_of[kw];
      } else {
        valid_range(wo, in_w, stride_w, pad_w, kw * dil_w, &t.lo, &t.hi);
      }
      if (++kw == kernel_w) {
        kw = 0;
        if (++kh == kernel_h) {
          kh = 0;
          ++c;
        }
      }
    }
  }
  // One panel row of the one-row case that touches the padding: zeros where it does.
  auto gather_row = [&](int64_t ih, const RowTap& t, int64_t ow0, float* out) {
    if (ih < 0 || ih >= in_h) {
      for (int i = 0; i < 32; ++i) out[i] = 0.0f;
      return;
    }
    const float* src = x + t.offset + ih * in_w;  // src[ow * stride_w] feeds output column ow
    for (int64_t i = 0; i < 32; ++i) {
      const int64_t ow = ow0 + i;
      out[i] = ow >= t.lo && ow < t.hi ? src[ow * stride_w] : 0.0f;
    }
  };
  for (int64_t q = j0; q < j0 + cols; q += nr, dst += static_cast<int64_t>(nr) * kc) {
    const int live = static_cast<int>(std::min<int64_t>(nr, j0 + cols - q));
    int count = 0;
    for (int64_t j = q, done = 0; done < live && count < 64;) {
      const int64_t oh = j / wo, ow = j % wo, len = std::min<int64_t>(live - done, wo - ow);
      segments[count++] = {oh, ow, len, done};
      j += len;
      done += len;
    }
    // The common case: the whole panel is one stretch of an output row, 32 wide: every p row is one
    // 128-byte copy at stride 1 (a strided gather otherwise), from the offset the table above gives.
    const bool one_row = count == 1 && live == 32 && nr == 32;
    if (one_row) {
      const int64_t oh = segments[0].oh, ow0 = segments[0].ow;
      for (int64_t p = 0; p < kc; ++p) {
        const RowTap& t = taps[p];
        const int64_t ih = oh * stride_h + t.row_off;
        float* const out = dst + p * 32;
        if (ih >= 0 && ih < in_h && t.lo <= ow0 && t.hi >= ow0 + 32) {
          const float* src = x + t.offset + ih * in_w;  // src[ow * stride_w] feeds output column ow
          if (stride_w == 1) {
            std::memcpy(out, src + ow0, 32 * sizeof(float));
          } else if (stride_w == 2) {
            for (int i = 0; i < 32; ++i) out[i] = src[2 * (ow0 + i)];  // constant stride: vector shuffles
          } else {
            for (int i = 0; i < 32; ++i) out[i] = src[stride_w * (ow0 + i)];
          }
        } else {
          gather_row(ih, t, ow0, out);
        }
      }
      continue;
    }
    // p = (c * Kh + kh) * Kw + kw, walked with counters.
    int64_t c = c0, kh = kh0, kw = kw0;
    for (int64_t p = p0; p < p0 + kc; ++p) {
      const float* const channel = x + c * plane;
      int64_t lo, hi;
      if (table) {
        lo = lo_of[kw];
        hi = hi_of[kw];
      } else {
        valid_range(wo, in_w, stride_w, pad_w, kw * dil_w, &lo, &hi);
      }
      const int64_t base = kw * dil_w - pad_w, row_off = kh * dil_h - pad_h;
      float* const out = dst + (p - p0) * nr;
      for (int s = 0; s < count; ++s) {
        const Segment& seg = segments[s];
        float* o = out + seg.offset - seg.ow;  // o[ow] for ow in the segment
        const int64_t ih = seg.oh * stride_h + row_off, end = seg.ow + seg.len;
        if (ih < 0 || ih >= in_h) {
          for (int64_t ow = seg.ow; ow < end; ++ow) o[ow] = 0.0f;
          continue;
        }
        const float* row = channel + ih * in_w;
        const int64_t a = std::clamp(lo, seg.ow, end), b = std::clamp(hi, a, end);
        for (int64_t ow = seg.ow; ow < a; ++ow) o[ow] = 0.0f;
        if (stride_w == 1) {
          const float* src = row + base;
          for (int64_t ow = a; ow < b; ++ow) o[ow] = src[ow];
        } else {
          for (int64_t ow = a; ow < b; ++ow) o[ow] = row[ow * stride_w + base];
        }
        for (int64_t ow = b; ow < end; ++ow) o[ow] = 0.0f;
      }
      for (int j = live; j < nr; ++j) out[j] = 0.0f;
      if (++kw == kernel_w) {
        kw = 0;
        if (++kh == kernel_h) {
          kh = 0;
          ++c;
        }
      }
    }
  }
}

}  // namespace omniloc::kernels
