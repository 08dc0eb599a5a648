// The fused expansion 1x1 + depthwise kernel (conv2d_expand_depthwise.h), written once against the depthwise
// kernels' vector type V and instantiated per ISA beside them (conv2d_depthwise.cpp, _avx2.cpp, _avx512.cpp):
// include only from those, after conv2d_depthwise_impl.h. Same rules as there: every function is a template on
// a V from its TU's anonymous namespace, no std:: templates, buffers are depthwise_detail::Buffer<V>.
//
// V provides, beyond the depthwise kernels' operations: expand_channels and expand_vectors, the expansion's
// register tile (expanded channels x vectors of pixels, each a chain of Cin FMAs; the tile's accumulators
// plus its pixel loads must fit the register file), and expand_block, the expanded channels of one work item
// (a multiple of expand_channels).
//
// Work item = (image, band of output rows, block of kChannelBlock expanded channels). For its band the item
// expands the input rows the band reads (span + (rows - 1) * stride of them, zero rows where the padding is)
// into one padded band per channel, laid out as the depthwise kernel's padded planes (depthwise_detail::
// PaddedLayout: the band is a plane of `span + (rows - 1) * stride` rows with pad_h 0), then runs the depthwise
// kernel's plane function on each. The expansion runs on the band's input rows as one run of pixels (rows are
// consecutive in NCHW, so even a 4x16 map gives its full register tile) into a buffer, from which each row
// goes into its padded row (depthwise_detail::fill_padded_row: the phase split of strided kernels); on rows as
// wide as a register tile (stride 1 or 2) it stores into the padded rows itself, de-interleaving in registers.
// The padding columns are never written, so they stay as the zeroed Buffer left them (as in the depthwise
// kernel); a padding row is cleared whenever a band uses it.
#pragma once

#include <omp.h>

#include <cstdint>
#include <cstring>

#include "engine/kernels/conv2d_depthwise_impl.h"
#include "engine/kernels/conv2d_expand_depthwise.h"
#include "engine/kernels/conv2d_pointwise_impl.h"

namespace omniloc::kernels::expand_depthwise_detail {

using depthwise_detail::Buffer;
using depthwise_detail::PaddedLayout;

// The scratch budget of one item's padded bands: with the expansion's buffer and the block's input rows beside
// it, that stays inside a 1 MiB L2 (features.2 of MobileNetV3-L, AVX-512: 24 channels x 9 rows).
constexpr int64_t kScratchBytes = 256 * 1024;

// acc[i][v] = b[i] + sum_k w[i * cin + k] * x[k * x_stride + v * width]: CB expanded channels x NV vectors of
// pixels, summed in k order.
template <class V, int CB, int NV>
inline void expand_accumulate(const float* x, int64_t x_stride, int64_t cin, const float* w, const float* b,
                              typename V::reg (&acc)[CB][NV]) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
#pragma GCC unroll 8
  for (int i = 0; i < CB; ++i) {
    const R bi = V::set1(b ? b[i] : 0.0f);
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) acc[i][v] = bi;
  }
  for (int64_t k = 0; k < cin; ++k) {
    const float* xk = x + k * x_stride;
    R xv[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) xv[v] = V::loadu(xk + v * W);
#pragma GCC unroll 8
    for (int i = 0; i < CB; ++i) {
      const R wv = V::set1(w[i * cin + k]);
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) acc[i][v] = V::fmadd(wv, xv[v], acc[i][v]);
    }
  }
}

// The tile of expand_accumulate, activated, to dst[i * dst_stride + v * width].
template <class V, int CB, int NV>
inline void expand_tile(const float* x, int64_t x_stride, int64_t cin, const float* w, const float* b,
                        ConvActivation act, float* dst, int64_t dst_stride) {
  typename V::reg acc[CB][NV];
  expand_accumulate<V, CB, NV>(x, x_stride, cin, w, b, acc);
  // The activation as a compile-time constant: the store loop unrolls and the tile stays in registers
  // (conv2d_pointwise_activation.h).
  conv_activation_detail::with_activation(act, [&](auto a) {
    constexpr ConvActivation A = decltype(a)::value;
#pragma GCC unroll 8
    for (int i = 0; i < CB; ++i)
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v)
        V::storeu(dst + i * dst_stride + v * V::width, conv_activation_detail::apply_static<V, A>(acc[i][v]));
  });
}

// The same tile of one input row's pixels stored straight into the band's padded rows (channel i's row at
// dst + i * dst_stride), instead of through a buffer and fill_padded_row. One phase (stride 1): pixel v * width
// + j at dst + even_off + v * width + j. Two phases (stride 2, NV even, the tile's first pixel even): each pair
// of vectors de-interleaved in registers, its even pixels to dst + even_off + v / 2 * width, its odd ones to
// dst + odd_off + v / 2 * width.
template <class V, int CB, int NV, int Phases>
inline void expand_tile_padded(const float* x, int64_t x_stride, int64_t cin, const float* w, const float* b,
                               ConvActivation act, float* dst, int64_t dst_stride, int64_t even_off,
                               int64_t odd_off) {
  static_assert(Phases == 1 || NV % 2 == 0, "two phases take the vectors in pairs");
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  R acc[CB][NV];
  expand_accumulate<V, CB, NV>(x, x_stride, cin, w, b, acc);
  conv_activation_detail::with_activation(act, [&](auto a) {
    constexpr ConvActivation A = decltype(a)::value;
#pragma GCC unroll 8
    for (int i = 0; i < CB; ++i) {
      float* row = dst + i * dst_stride;
      if constexpr (Phases == 1) {
#pragma GCC unroll 4
        for (int v = 0; v < NV; ++v)
          V::storeu(row + even_off + v * W, conv_activation_detail::apply_static<V, A>(acc[i][v]));
      } else {
#pragma GCC unroll 4
        for (int v = 0; v < NV; v += 2) {
          R even, odd;
          V::deinterleave2(conv_activation_detail::apply_static<V, A>(acc[i][v]),
                           conv_activation_detail::apply_static<V, A>(acc[i][v + 1]), even, odd);
          V::storeu(row + even_off + v / 2 * W, even);
          V::storeu(row + odd_off + v / 2 * W, odd);
        }
      }
    }
  });
}

// CB channels of one input row of `width` pixels into their padded rows (row of channel i at
// rows + i * row_stride; padding pad_w; stride 1 or 2, Phases = l.phases): whole tiles, then Phases vectors at a
// time, then the last pixels one by one (nothing is read past the row).
template <class V, int CB, int Phases>
void expand_row_block_padded(const float* x, int64_t x_stride, int64_t cin, int64_t width, const float* w,
                             const float* b, ConvActivation act, float* rows, int64_t row_stride, int64_t pad_w,
                             int64_t phase_len) {
  constexpr int64_t W = V::width;
  constexpr int NV = V::expand_vectors;
  // Where pixel p goes: one phase, pad_w + p; two, the phase of padded column pad_w + p at index p / 2.
  const int64_t even_base = Phases == 1 ? pad_w : (pad_w & 1) * phase_len + pad_w / 2;
  const int64_t odd_base = Phases == 1 ? pad_w : (1 - (pad_w & 1)) * phase_len + (pad_w + 1) / 2;
  const auto offsets = [&](int64_t p, int64_t& even_off, int64_t& odd_off) {
    even_off = Phases == 1 ? even_base + p : even_base + p / 2;
    odd_off = Phases == 1 ? even_base + p : odd_base + p / 2;
  };
  int64_t p = 0, eo = 0, oo = 0;
  for (; p + NV * W <= width; p += NV * W) {
    offsets(p, eo, oo);
    expand_tile_padded<V, CB, NV, Phases>(x + p, x_stride, cin, w, b, act, rows, row_stride, eo, oo);
  }
  for (; p + Phases * W <= width; p += Phases * W) {
    offsets(p, eo, oo);
    expand_tile_padded<V, CB, Phases, Phases>(x + p, x_stride, cin, w, b, act, rows, row_stride, eo, oo);
  }
  for (; p < width; ++p) {
    const int64_t at = Phases == 1 ? even_base + p : (p % 2 ? odd_base : even_base) + p / 2;
    for (int i = 0; i < CB; ++i) {
      float s = b ? b[i] : 0.0f;
      for (int64_t k = 0; k < cin; ++k) s = w[i * cin + k] * x[k * x_stride + p] + s;
      rows[i * row_stride + at] = conv_activation_detail::apply_one(act, s);
    }
  }
}

// `channels` expanded channels of one input row into their padded rows: tiles of expand_channels, the rest by
// 4, 2 and 1 (as expand_pixels).
template <class V, int Phases>
void expand_row_padded(const float* x, int64_t x_stride, int64_t cin, int64_t width, int64_t channels,
                       const float* w, const float* b, ConvActivation act, float* rows, int64_t row_stride,
                       int64_t pad_w, int64_t phase_len) {
  over_channel_tiles<V::expand_channels>(channels, [&](auto cb_c, int64_t c) {
    constexpr int N = decltype(cb_c)::value;
    expand_row_block_padded<V, N, Phases>(x, x_stride, cin, width, w + c * cin, b ? b + c : nullptr, act,
                                          rows + c * row_stride, row_stride, pad_w, phase_len);
  });
}

// CB channels of `pixels` consecutive pixels: whole tiles, single vectors, then the last pixels one by one
// (nothing is read past `pixels`).
template <class V, int CB>
void expand_block(const float* x, int64_t x_stride, int64_t cin, int64_t pixels, const float* w, const float* b,
                  ConvActivation act, float* dst, int64_t dst_stride) {
  constexpr int64_t W = V::width;
  constexpr int NV = V::expand_vectors;
  int64_t p = 0;
  for (; p + NV * W <= pixels; p += NV * W) expand_tile<V, CB, NV>(x + p, x_stride, cin, w, b, act, dst + p, dst_stride);
  for (; p + W <= pixels; p += W) expand_tile<V, CB, 1>(x + p, x_stride, cin, w, b, act, dst + p, dst_stride);
  for (; p < pixels; ++p)
    for (int i = 0; i < CB; ++i) {
      float s = b ? b[i] : 0.0f;
      for (int64_t k = 0; k < cin; ++k) s = w[i * cin + k] * x[k * x_stride + p] + s;
      dst[i * dst_stride + p] = conv_activation_detail::apply_one(act, s);
    }
}

// run(std::integral_constant<int, N>{}, c) over `channels` channels in tiles of N = CB from c = 0, then one
// of 4, 2 and 1 for what is left (the register tile's channel count as a compile-time constant).
template <int CB, class Run>
void over_channel_tiles(int64_t channels, Run&& run) {
  int64_t c = 0;
  for (; c + CB <= channels; c += CB) run(std::integral_constant<int, CB>{}, c);
  if constexpr (CB > 4)
    if (c + 4 <= channels) run(std::integral_constant<int, 4>{}, c), c += 4;
  if constexpr (CB > 2)
    if (c + 2 <= channels) run(std::integral_constant<int, 2>{}, c), c += 2;
  if (c < channels) run(std::integral_constant<int, 1>{}, c);
}

// `channels` expanded channels (weights w [channels, cin], bias b) of `pixels` pixels of x (channel stride
// x_stride) into dst (channel stride dst_stride): tiles of expand_channels, the rest by 4, 2 and 1.
template <class V>
void expand_pixels(const float* x, int64_t x_stride, int64_t cin, int64_t pixels, int64_t channels, const float* w,
                   const float* b, ConvActivation act, float* dst, int64_t dst_stride) {
  over_channel_tiles<V::expand_channels>(channels, [&](auto cb_c, int64_t c) {
    constexpr int N = decltype(cb_c)::value;
    expand_block<V, N>(x, x_stride, cin, pixels, w + c * cin, b ? b + c : nullptr, act, dst + c * dst_stride,
                       dst_stride);
  });
}

// The projection of one band's depthwise outputs (bandbuf [Ce][band_stride], the band's rows_out x wo pixels
// first) into the block's output rows: the direct pointwise kernel's tiles (conv2d_pointwise_impl.h) on a plane
// whose x is the band and whose y and residual are the block's output planes from the band's first row.
template <class V>
void project_band(const ExpandDepthwiseArgs& a, int64_t n, int64_t oh0, int64_t pixels, const float* bandbuf,
                  int64_t band_stride, float* xbuf) {
  using pointwise_detail::column_blocks;
  constexpr int NV = V::pointwise_vectors;
  constexpr int64_t W = V::width, BLOCK = NV * W;
  const ConvGeometry& g = a.depthwise;
  const int64_t ce = g.in_channels, m = a.out_channels, hw = g.out_h() * g.out_w(), off = oh0 * g.out_w();
  const pointwise_detail::Plane pl{ce, band_stride, hw, bandbuf, a.project_weight, a.project_bias,
                                   a.residual ? a.residual + n * m * hw + off : nullptr, a.y + n * m * hw + off,
                                   a.project_activation};
  const int64_t full = pixels / BLOCK, single = (pixels - full * BLOCK) / W, tail = pixels - full * BLOCK - single * W;
  // Blocks of pixels whose x columns stay in L1 while every output channel's tiles pass over them.
  const int64_t chunk = pointwise_detail::kChunkFloats / (ce * BLOCK) > 1 ? pointwise_detail::kChunkFloats / (ce * BLOCK) : 1;
  for (int64_t b0 = 0; b0 < full; b0 += chunk)
    column_blocks<V, NV>(pl, 0, m, bandbuf + b0 * BLOCK, band_stride, b0 * BLOCK, full - b0 < chunk ? full - b0 : chunk,
                         BLOCK);
  pointwise_detail::column_rest<V>(pl, 0, m, full * BLOCK, single, tail, xbuf);
}

template <class V>
void forward(const ExpandDepthwiseArgs& a) {
  const ConvGeometry& g = a.depthwise;
  const bool expand = a.expand_weight != nullptr, project = a.project_weight != nullptr;
  const int64_t ce = g.in_channels, cin = a.in_channels, in_h = g.in_h, in_w = g.in_w;
  const int64_t ho = g.out_h(), wo = g.out_w(), taps = g.kernel_area(), in_plane = in_h * in_w;
  const int64_t span = (g.kernel_h - 1) * g.dilation_h + 1;  // input rows one output row reads
  const PaddedLayout full = depthwise_detail::padded_layout<V>(g);
  const int64_t cblk = ce < V::expand_block ? ce : V::expand_block;
  // Output rows per band: as many as the budget holds (at least one); a multiple of 4 at stride 1, the
  // depthwise plane function's row blocks.
  const int64_t budget_rows = kScratchBytes / (cblk * full.row_len() * static_cast<int64_t>(sizeof(float)));
  int64_t band = budget_rows > span ? (budget_rows - span) / g.stride_h + 1 : 1;
  if (g.stride_h == 1 && band >= 8) band = band / 4 * 4;
  if (band > ho) band = ho;
  const int64_t bands = (ho + band - 1) / band, cblocks = (ce + cblk - 1) / cblk;
  ConvGeometry band_g = g;
  band_g.in_h = (band - 1) * g.stride_h + span;
  band_g.pad_h = 0;
  const PaddedLayout l = depthwise_detail::padded_layout<V>(band_g);  // the full plane's rows, band_g.in_h of them
  const int64_t plane = l.size(), row_len = l.row_len();
  // Stride 1 or 2 on rows of at least a whole register tile: the expansion stores into the padded rows itself,
  // a row at a time (MobileNetV3-L's features.2 in bench_conv, one thread: 381 -> 290 us; the row copies were
  // 83 us of it). Otherwise it runs the band's rows as one run of pixels (full tiles on narrow maps) into a
  // buffer, copied row by row.
  const bool direct = l.phases <= 2 && in_w >= V::expand_vectors * V::width;
  // The expansion's buffer: one channel's band_g.in_h input rows, rounded up to whole vectors.
  const int64_t tmp_stride = !expand || direct ? 0 : (band_g.in_h * in_w + V::width - 1) / V::width * V::width;
  const depthwise_detail::TapOffsets<V> taps_of(band_g, l);
  const int64_t* tap_off = taps_of.off;
  void (*plane_fn)(const ConvGeometry&, const PaddedLayout&, const int64_t*, const float*, const float*, float,
                   ConvActivation, float*) = depthwise_detail::forward_plane<V>;
  if (g.stride_h == 1 && g.dilation_h == 1 && g.kernel_h == g.kernel_w) {
    if (g.kernel_h == 3) plane_fn = depthwise_detail::forward_plane<V, 3, 3>;
    if (g.kernel_h == 5) plane_fn = depthwise_detail::forward_plane<V, 5, 5>;
    if (g.kernel_h == 7) plane_fn = depthwise_detail::forward_plane<V, 7, 7>;
  }

  // Band bi of image n, expanded channels c0 .. c0 + cblk - 1: the depthwise outputs of channel c to
  // out + c * out_stride (the band's rows, wo apart).
  auto band_channels = [&](int64_t n, int64_t bi, int64_t cb, float* scratch, float* tmp, float* out,
                           int64_t out_stride) {
    const int64_t oh0 = bi * band, rows_out = ho - oh0 < band ? ho - oh0 : band;
    const int64_t c0 = cb * cblk, cn = ce - c0 < cblk ? ce - c0 : cblk;
    ConvGeometry item_g = band_g;  // the last band may be shorter; its layout is the same, fewer rows used
    item_g.in_h = (rows_out - 1) * g.stride_h + span;
    const float* xn = a.x + n * cin * in_plane;
    const float* ew = expand ? a.expand_weight + c0 * cin : nullptr;
    const float* eb = expand && a.expand_bias ? a.expand_bias + c0 : nullptr;
    // Band row r is input row ih0 + r; rows [r_first, r_last) are inside the input, the rest are padding.
    const int64_t ih0 = oh0 * g.stride_h - g.pad_h;
    const int64_t r_first = ih0 < 0 ? -ih0 : 0;
    const int64_t r_last = in_h - ih0 < item_g.in_h ? in_h - ih0 : item_g.in_h;
    for (int64_t r = 0; r < item_g.in_h; ++r)
      if (r < r_first || r >= r_last)
        for (int64_t ci = 0; ci < cn; ++ci) std::memset(scratch + ci * plane + r * row_len, 0, sizeof(float) * row_len);
    if (r_last > r_first && !expand) {
      // No expansion (a block whose depthwise reads its input): the input channels' rows themselves.
      for (int64_t ci = 0; ci < cn; ++ci)
        for (int64_t r = r_first; r < r_last; ++r)
          depthwise_detail::fill_padded_row<V>(g, l, xn + (c0 + ci) * in_plane + (ih0 + r) * in_w,
                                               scratch + ci * plane + r * row_len);
    } else if (r_last > r_first && direct) {
      for (int64_t r = r_first; r < r_last; ++r) {
        const float* xr = xn + (ih0 + r) * in_w;
        float* rows = scratch + r * row_len;
        if (l.phases == 1)
          expand_row_padded<V, 1>(xr, in_plane, cin, in_w, cn, ew, eb, a.expand_activation, rows, plane, g.pad_w,
                                  l.phase_len);
        else
          expand_row_padded<V, 2>(xr, in_plane, cin, in_w, cn, ew, eb, a.expand_activation, rows, plane, g.pad_w,
                                  l.phase_len);
      }
    } else if (r_last > r_first) {
      expand_pixels<V>(xn + (ih0 + r_first) * in_w, in_plane, cin, (r_last - r_first) * in_w, cn, ew, eb,
                       a.expand_activation, tmp, tmp_stride);
      for (int64_t ci = 0; ci < cn; ++ci)
        for (int64_t r = r_first; r < r_last; ++r)
          depthwise_detail::fill_padded_row<V>(g, l, tmp + ci * tmp_stride + (r - r_first) * in_w,
                                               scratch + ci * plane + r * row_len);
    }
    for (int64_t ci = 0; ci < cn; ++ci) {
      const int64_t c = c0 + ci;
      plane_fn(item_g, l, tap_off, scratch + ci * plane, a.depthwise_weight + c * taps,
               a.depthwise_bias ? a.depthwise_bias[c] : 0.0f, a.depthwise_activation, out + c * out_stride);
    }
  };

  const int64_t macs = g.batch * ce * (ho * wo * taps + (expand ? in_plane * cin : 0)) +
                       (project ? g.batch * a.out_channels * ce * ho * wo : 0);
  const bool serial_size = omp_in_parallel() || omp_get_max_threads() == 1 || macs < depthwise_detail::kParallelMinMacs;
  // Work item: without the projection (image, band, channel block), straight into y; with it (image, band),
  // every channel block's depthwise outputs into the band's buffer, which the projection then reads while it is
  // still in L2: the expanded map and the depthwise output never reach memory, only the block's input and output
  // (and residual) do.
  const int64_t band_stride = band * wo;
  const int64_t items = project ? g.batch * bands : g.batch * bands * cblocks;
  auto run = [&](int64_t item, float* scratch, float* tmp, float* bandbuf, float* xbuf) {
    if (!project) {
      const int64_t n = item / (bands * cblocks), bi = item / cblocks % bands, cb = item % cblocks;
      band_channels(n, bi, cb, scratch, tmp, a.y + (n * ce * ho + bi * band) * wo, ho * wo);
      return;
    }
    const int64_t n = item / bands, bi = item % bands;
    for (int64_t cb = 0; cb < cblocks; ++cb) band_channels(n, bi, cb, scratch, tmp, bandbuf, band_stride);
    const int64_t oh0 = bi * band, rows_out = ho - oh0 < band ? ho - oh0 : band;
    project_band<V>(a, n, oh0, rows_out * wo, bandbuf, band_stride, xbuf);
  };
  const int64_t bandbuf_floats = project ? ce * band_stride : 0, xbuf_floats = project ? ce * V::width : 0;
  if (serial_size || items < 2) {
    Buffer<V> scratch(cblk * plane), tmp(cblk * tmp_stride), bandbuf(bandbuf_floats), xbuf(xbuf_floats);
    for (int64_t i = 0; i < items; ++i) run(i, scratch.data, tmp.data, bandbuf.data, xbuf.data);
    return;
  }
  const int threads = omp_get_max_threads();
  BalancedRange range(items, threads);
#pragma omp parallel num_threads(threads)
  {
    Buffer<V> scratch(cblk * plane), tmp(cblk * tmp_stride), bandbuf(bandbuf_floats), xbuf(xbuf_floats);
    range.run(omp_get_thread_num(), [&](int64_t i) { run(i, scratch.data, tmp.data, bandbuf.data, xbuf.data); });
  }
}

}  // namespace omniloc::kernels::expand_depthwise_detail
