// The grouped-convolution kernels (ResNeXt: 64 groups of 4..32 channels), forward and backward, written once
// against the thin vector type V of conv2d_depthwise_impl.h (same rules: instantiated per ISA in
// conv2d_depthwise.cpp, conv2d_depthwise_avx2.cpp, conv2d_depthwise_avx512.cpp, after that header; no std::
// templates). They use its padded, stride-phase-split planes: tap (kh, kw) of output (oh, ow) is the float at
// oh * stride_h * row_len + tap_offset[kh * Kw + kw] + ow of the input channel's padded plane, for every stride
// and dilation, so each tap is one unaligned vector load per V::width outputs.
//
// Why direct kernels: per-group GEMMs have M = Cout/G = 4..32 rows (forward, grad weight) or an inner dimension of
// Cout/G (grad input, whose [Cin/G * Kh * Kw, Ho * Wo] panel then needs col2im): far below the GEMM micro-tile,
// so most of each tile's FMAs are wasted and the panels cost more memory traffic than the arithmetic.
#pragma once

#include "engine/balanced_range.h"
#include "engine/kernels/conv2d_depthwise_impl.h"

namespace omniloc::kernels::depthwise_detail {

// ---- forward --------------------------------------------------------------------------------------------------
// Per (image, group): the group's input planes go to padded scratches as above; then for blocks of OCB output
// channels x NV vectors of outputs, every (input channel, tap) loads NV input vectors once and feeds OCB * NV
// accumulators (OCB broadcast weights). Per-group GEMMs would have M = Cout_g = 4..32 rows, far below the GEMM
// micro-tile; this keeps all FMAs useful. The NV vectors are NV / vpr consecutive output rows of vpr vectors
// each: on maps narrower than NV vectors (ResNeXt's 8x32 and 4x16 layers) one row alone would leave most
// accumulators idle and the FMAs waiting on each other (37 % of peak at 8x32 with one vector per block).
struct GroupedSpan {
  int64_t oh = 0, ow = 0;  // the block's first output
  int vpr = 1;             // vectors per output row in this block (rows = NV / vpr)
};

template <class V, int OCB, int NV>
void grouped_block(const ConvGeometry& g, const PaddedLayout& l, const int64_t* tap_off, const float* scratch,
                   const float* const* wrow, const float* bias, ConvActivation act, float* const* out,
                   GroupedSpan span) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  const int64_t cin_g = g.in_per_group(), taps = g.kernel_area(), wo = g.out_w();
  int64_t in_off[NV], out_off[NV], live[NV];  // vector v: row v / vpr, column (v % vpr) * W of the block
  for (int v = 0; v < NV; ++v) {
    const int64_t r = v / span.vpr, c = span.ow + (v % span.vpr) * W;
    in_off[v] = r * g.stride_h * l.row_len() + c;
    out_off[v] = r * wo + c;
    live[v] = wo - c < W ? wo - c : W;  // no std:: templates in these headers (one copy per ISA)
  }
  R acc[OCB][NV];
  for (int o = 0; o < OCB; ++o)
    for (int v = 0; v < NV; ++v) acc[o][v] = V::set1(bias ? bias[o] : 0.0f);
  for (int64_t ic = 0; ic < cin_g; ++ic) {
    const float* base = scratch + ic * l.size() + span.oh * g.stride_h * l.row_len();
    for (int64_t t = 0; t < taps; ++t) {
      const float* p = base + tap_off[t];
      R xv[NV];
      for (int v = 0; v < NV; ++v) xv[v] = V::loadu(p + in_off[v]);
      for (int o = 0; o < OCB; ++o) {
        const R wv = V::set1(wrow[o][ic * taps + t]);
        for (int v = 0; v < NV; ++v) acc[o][v] = V::fmadd(wv, xv[v], acc[o][v]);
      }
    }
  }
  // The activation as a compile-time constant (conv2d_pointwise_activation.h), in registers: a stem's Hardswish
  // or SiLU is no pass over the output afterwards.
  conv_activation_detail::with_activation(act, [&](auto a) {
    constexpr ConvActivation A = decltype(a)::value;
    for (int o = 0; o < OCB; ++o)
      for (int v = 0; v < NV; ++v) {
        const R res = conv_activation_detail::apply_static<V, A>(acc[o][v]);
        float* dst = out[o] + span.oh * wo + out_off[v];
        if (live[v] == W) {
          V::storeu(dst, res);
        } else {
          alignas(64) float tail[W];
          V::storeu(tail, res);
          for (int64_t i = 0; i < live[v]; ++i) dst[i] = tail[i];
        }
      }
  });
}

// Output rows oh_begin .. oh_end - 1 of OCB channels.
template <class V, int OCB>
void grouped_rows(const ConvGeometry& g, const PaddedLayout& l, const int64_t* tap_off, const float* scratch,
                  const float* w_oc, const float* bias, ConvActivation act, float* y_oc, int64_t oh_begin,
                  int64_t oh_end) {
  constexpr int64_t W = V::width;
  constexpr int NV = V::grouped_vectors;
  const int64_t ho = g.out_h(), wo = g.out_w(), wsize = g.in_per_group() * g.kernel_area();
  const float* wrow[OCB];
  float* out[OCB];  // output channel o's plane
  for (int o = 0; o < OCB; ++o) wrow[o] = w_oc + o * wsize, out[o] = y_oc + o * ho * wo;
  const int64_t vectors_per_row = (wo + W - 1) / W;
  int64_t oh = oh_begin;
  // Narrow maps: blocks of NV / vpr whole rows (vpr = the vectors a row needs, when it divides NV).
  if (vectors_per_row < NV && NV % vectors_per_row == 0) {
    const int vpr = static_cast<int>(vectors_per_row);
    const int64_t rows = NV / vpr;
    for (; oh + rows <= oh_end; oh += rows)
      grouped_block<V, OCB, NV>(g, l, tap_off, scratch, wrow, bias, act, out, GroupedSpan{oh, 0, vpr});
  }
  for (; oh < oh_end; ++oh) {
    int64_t ow = 0;
    for (; ow + NV * W <= wo; ow += NV * W)
      grouped_block<V, OCB, NV>(g, l, tap_off, scratch, wrow, bias, act, out, GroupedSpan{oh, ow, NV});
    for (; ow < wo; ow += W)
      grouped_block<V, OCB, 1>(g, l, tap_off, scratch, wrow, bias, act, out, GroupedSpan{oh, ow, 1});
  }
}

// Padded planes of a task beyond this go band by band (grouped_forward), kBandRows output rows at a time.
constexpr int64_t kBandedScratchBytes = 512 * 1024;
constexpr int64_t kBandRows = 8;

template <class V>
void grouped_forward(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y,
                     ConvActivation act) {
  const PaddedLayout l = padded_layout<V>(g);
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), taps = g.kernel_area();
  const int64_t in_plane = g.in_h * g.in_w, out_plane = g.out_h() * g.out_w();
  const int64_t tasks = g.batch * g.groups;
  const TapOffsets<V> taps_of(g, l);
  const int64_t* tap_off = taps_of.off;
  // Every output channel of task (n, grp), output rows oh_begin .. oh_end - 1, from its padded input planes.
  auto task_rows = [&](int64_t n, int64_t grp, const float* scratch, int64_t oh_begin, int64_t oh_end) {
    int64_t oc = 0;
    auto run = [&](auto ocb) {
      constexpr int OCB = decltype(ocb)::value;
      const int64_t c = grp * cout_g + oc;
      grouped_rows<V, OCB>(g, l, tap_off, scratch, w + c * cin_g * taps, bias ? bias + c : nullptr, act,
                           y + (n * g.out_channels + c) * out_plane, oh_begin, oh_end);
      oc += OCB;
    };
    while (oc + 4 <= cout_g) run(std::integral_constant<int, 4>{});
    if (oc + 2 <= cout_g) run(std::integral_constant<int, 2>{});
    if (oc < cout_g) run(std::integral_constant<int, 1>{});
  };
  // Fewer tasks than threads (a stem such as MobileNetV3-L's 3 -> 16: one group of one image, one thread's
  // work): the threads share each task by rows. Each fills a contiguous band of the padded input rows and then
  // computes the output rows that read that band, so what a thread reads is, but for a halo row, what it wrote.
  const int threads = omp_in_parallel() ? 1 : omp_get_max_threads();
  const int64_t ho = g.out_h(), macs = tasks * cout_g * out_plane * cin_g * taps;
  if (tasks < threads && ho >= 2 * threads && macs >= (int64_t(1) << 21)) {
    Buffer<V> scratch(cin_g * l.size());
    for (int64_t task = 0; task < tasks; ++task) {
      const int64_t n = task / g.groups, grp = task % g.groups;
      const float* xg = x + (n * g.in_channels + grp * cin_g) * in_plane;
#pragma omp parallel num_threads(threads)
      {
#pragma omp for schedule(static)
        for (int64_t ih = 0; ih < g.in_h; ++ih)
          for (int64_t ic = 0; ic < cin_g; ++ic)
            fill_padded_row<V>(g, l, xg + ic * in_plane + ih * g.in_w,
                               scratch.data + ic * l.size() + (ih + g.pad_h) * l.row_len());
        // (the omp for's barrier: every row is filled)
#pragma omp for schedule(static)
        for (int t = 0; t < threads; ++t) task_rows(n, grp, scratch.data, t * ho / threads, (t + 1) * ho / threads);
      }
    }
    return;
  }
  // A task whose padded planes outgrow L2 (a stem on a full-size image: MobileNetV3-L's 3 x 130 x 514) is
  // filled and computed in bands of output rows, each band's input rows copied right before the rows that read
  // them, so the copy is still in cache when it is read (bench_conv, one thread, best of five: MobileNetV3-L's
  // features.0 130-139 -> 125-129 us, AlexNet's 11x11 on the grouped kernel 1353-1365 -> 1335-1337 us).
  const int64_t span = (g.kernel_h - 1) * g.dilation_h + 1;
  const bool banded = cin_g * l.size() * static_cast<int64_t>(sizeof(float)) > kBandedScratchBytes && ho > 8;
  const int team = tasks > 1 ? threads : 1;
  BalancedRange range(tasks, team);
  auto work = [&](int thread) {
    Buffer<V> scratch(cin_g * l.size());
    auto body = [&](int64_t task) {
      const int64_t n = task / g.groups, grp = task % g.groups;
      const float* xg = x + (n * g.in_channels + grp * cin_g) * in_plane;
      if (!banded) {
        for (int64_t ic = 0; ic < cin_g; ++ic) fill_padded<V>(g, l, xg + ic * in_plane, scratch.data + ic * l.size());
        task_rows(n, grp, scratch.data, 0, g.out_h());
        return;
      }
      int64_t filled = 0;  // input rows [0, filled) are in the scratch
      for (int64_t oh0 = 0; oh0 < ho; oh0 += kBandRows) {
        const int64_t oh1 = oh0 + kBandRows < ho ? oh0 + kBandRows : ho;
        const int64_t need = (oh1 - 1) * g.stride_h - g.pad_h + span;  // input rows the band reads, exclusive
        for (; filled < need && filled < g.in_h; ++filled)
          for (int64_t ic = 0; ic < cin_g; ++ic)
            fill_padded_row<V>(g, l, xg + ic * in_plane + filled * g.in_w,
                               scratch.data + ic * l.size() + (filled + g.pad_h) * l.row_len());
        task_rows(n, grp, scratch.data, oh0, oh1);
      }
    };
    range.run(thread, body);
  };
  if (team == 1) return work(0);  // no one-thread region (~1 us, docs/threading.md)
#pragma omp parallel num_threads(team)
  work(omp_get_thread_num());
}

// Copies the group's grad_y planes [cout_g][ho][wo] into rows padded with zeros to whole vectors ([cout_g][ho]
// [wo_vec]): the last vector of a row then reads zeros, which add nothing to any sum.
template <class V>
void copy_padded_rows(const float* gy, int64_t planes, int64_t ho, int64_t wo, int64_t wo_vec, float* dst) {
  for (int64_t p = 0; p < planes; ++p)
    for (int64_t oh = 0; oh < ho; ++oh) {
      float* row = dst + (p * ho + oh) * wo_vec;
      std::memcpy(row, gy + (p * ho + oh) * wo, sizeof(float) * wo);
      for (int64_t i = wo; i < wo_vec; ++i) row[i] = 0.0f;
    }
}

// ---- grad input ---------------------------------------------------------------------------------------------
// grad_x[ic] = sum over the group's output channels oc and taps t of w[oc][ic][t] * grad_y[oc] scattered to the
// tap's input positions. Per (image, group) the group's input-channel planes are padded scratches (zeroed); for
// ICB input channels and NV vector positions (whole rows' worth of output pixels, so narrow maps fill the block
// too) and one tap, the sum over oc stays in ICB * NV registers: per oc, NV grad_y loads and ICB weight
// broadcasts feed ICB * NV FMAs; then one read-modify-write per vector adds it into the scratch. The interior of
// each scratch is then the channel's grad_x.
template <class V, int ICB, int NV>
void grouped_input_block(int64_t cout_g, int64_t gy_plane, const float* gy, const int64_t* gy_off,
                         const float* wt, int64_t cin_g, float* const* dst, const int64_t* dst_off) {
  using R = typename V::reg;
  R acc[ICB][NV];
  for (int i = 0; i < ICB; ++i)
    for (int v = 0; v < NV; ++v) acc[i][v] = V::zero();
  for (int64_t oc = 0; oc < cout_g; ++oc) {
    R gv[NV];
    for (int v = 0; v < NV; ++v) gv[v] = V::loadu(gy + oc * gy_plane + gy_off[v]);
    const float* wr = wt + oc * cin_g;  // w[oc][ic0 + i][t] = wr[i]
    for (int i = 0; i < ICB; ++i) {
      const R wv = V::set1(wr[i]);
      for (int v = 0; v < NV; ++v) acc[i][v] = V::fmadd(wv, gv[v], acc[i][v]);
    }
  }
  for (int i = 0; i < ICB; ++i)
    for (int v = 0; v < NV; ++v) {
      float* d = dst[i] + dst_off[v];
      V::storeu(d, V::add(V::loadu(d), acc[i][v]));
    }
}

template <class V>
void grouped_backward_input(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x) {
  constexpr int64_t W = V::width;
  constexpr int NV = V::grouped_vectors;
  const PaddedLayout l = padded_layout<V>(g);
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), taps = g.kernel_area();
  const int64_t ho = g.out_h(), wo = g.out_w(), wo_vec = (wo + W - 1) / W * W, row_vectors = wo_vec / W;
  const int64_t positions = ho * row_vectors, gy_plane = ho * wo_vec;
  const int64_t tasks = g.batch * g.groups;
  const TapOffsets<V> taps_of(g, l);
  const int64_t* tap_off = taps_of.off;
#pragma omp parallel if (!omp_in_parallel() && tasks > 1)
  {
    Buffer<V> scratch(cin_g * l.size());
    Buffer<V> gy(cout_g * gy_plane);
    Buffer<V> wt(taps * cout_g * cin_g);  // the group's weights as [t][oc][ic]: a block's ICB weights adjacent
#pragma omp for schedule(static)
    for (int64_t task = 0; task < tasks; ++task) {
      const int64_t n = task / g.groups, grp = task % g.groups;
      std::memset(scratch.data, 0, sizeof(float) * cin_g * l.size());
      copy_padded_rows<V>(grad_y + (n * g.out_channels + grp * cout_g) * ho * wo, cout_g, ho, wo, wo_vec, gy.data);
      const float* wg = w + grp * cout_g * cin_g * taps;
      for (int64_t oc = 0; oc < cout_g; ++oc)
        for (int64_t ic = 0; ic < cin_g; ++ic)
          for (int64_t t = 0; t < taps; ++t) wt.data[(t * cout_g + oc) * cin_g + ic] = wg[(oc * cin_g + ic) * taps + t];
      int64_t ic0 = 0;
      auto run = [&](auto icb) {
        constexpr int ICB = decltype(icb)::value;
        auto block = [&](auto nv, int64_t p0) {
          constexpr int BV = decltype(nv)::value;
          int64_t gy_off[BV], dst_off[BV];
          for (int v = 0; v < BV; ++v) {
            const int64_t oh = (p0 + v) / row_vectors, ow = (p0 + v) % row_vectors * W;
            gy_off[v] = oh * wo_vec + ow;
            dst_off[v] = oh * g.stride_h * l.row_len() + ow;
          }
          for (int64_t t = 0; t < taps; ++t) {
            float* dst[ICB];
            for (int i = 0; i < ICB; ++i) dst[i] = scratch.data + (ic0 + i) * l.size() + tap_off[t];
            grouped_input_block<V, ICB, BV>(cout_g, gy_plane, gy.data, gy_off, wt.data + t * cout_g * cin_g + ic0,
                                            cin_g, dst, dst_off);
          }
        };
        int64_t p = 0;
        for (; p + NV <= positions; p += NV) block(std::integral_constant<int, NV>{}, p);
        for (; p < positions; ++p) block(std::integral_constant<int, 1>{}, p);
        ic0 += ICB;
      };
      while (ic0 + 4 <= cin_g) run(std::integral_constant<int, 4>{});
      if (ic0 + 2 <= cin_g) run(std::integral_constant<int, 2>{});
      if (ic0 < cin_g) run(std::integral_constant<int, 1>{});
      for (int64_t ic = 0; ic < cin_g; ++ic)
        copy_out_padded<V>(g, l, scratch.data + ic * l.size(),
                           grad_x + (n * g.in_channels + grp * cin_g + ic) * g.in_h * g.in_w);
    }
  }
}

// ---- grad weight --------------------------------------------------------------------------------------------
// grad_w[oc][ic][t] = sum over images and output pixels of grad_y[oc] * (input channel ic at tap t). One thread
// owns each group's grad_w (deterministic, no atomics) and walks the images: the group's input planes go to
// padded scratches and its grad_y planes to zero-padded rows; then for OCB output channels x TB taps of one input
// channel, one pass keeps OCB * TB vector sums in registers: per vector of pixels, OCB grad_y loads and TB input
// loads feed OCB * TB FMAs. A pass covers a tile: on large maps a band of rows of one image (so the band's grad_y
// and input rows stay in L1 across the passes), on small maps several whole images (so the sums' loads and stores
// between passes and the call itself are paid once per several images, not per 4x16 map). The sums live in
// memory between tiles and are reduced across lanes at the end.
struct WeightTile {
  int64_t images, oh0, oh1;    // the images of the tile (consecutive in the scratch), and its output rows
  int64_t x_image, gy_image;   // floats from one image's scratch / grad_y rows to the next
};

template <class V, int OCB, int TB>
void grouped_weight_block(const PaddedLayout& l, int64_t stride_h, const WeightTile& tile, int64_t wo_vec,
                          const float* gy, int64_t gy_plane, const float* xs, const int64_t* toff, float* sums,
                          int64_t sum_oc_stride) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  R acc[OCB][TB];
  for (int o = 0; o < OCB; ++o)
    for (int t = 0; t < TB; ++t) acc[o][t] = V::loadu(sums + o * sum_oc_stride + t * W);
  for (int64_t img = 0; img < tile.images; ++img)
    for (int64_t oh = tile.oh0; oh < tile.oh1; ++oh) {
      const float* src = xs + img * tile.x_image + oh * stride_h * l.row_len();
      const float* gr = gy + img * tile.gy_image + oh * wo_vec;
      for (int64_t ow = 0; ow < wo_vec; ow += W) {
        R gv[OCB];
        for (int o = 0; o < OCB; ++o) gv[o] = V::loadu(gr + o * gy_plane + ow);
        for (int t = 0; t < TB; ++t) {
          const R xv = V::loadu(src + toff[t] + ow);
          for (int o = 0; o < OCB; ++o) acc[o][t] = V::fmadd(gv[o], xv, acc[o][t]);
        }
      }
    }
  for (int o = 0; o < OCB; ++o)
    for (int t = 0; t < TB; ++t) V::storeu(sums + o * sum_oc_stride + t * W, acc[o][t]);
}

template <class V>
void grouped_backward_weight(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w) {
  constexpr int64_t W = V::width;
  // Taps per pass: OCB (4) * TB sums + OCB grad_y vectors + 1 input vector must fit the register file.
  constexpr int TB = V::grouped_vectors >= 4 ? 6 : 2;
  const PaddedLayout l = padded_layout<V>(g);
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), taps = g.kernel_area();
  const int64_t ho = g.out_h(), wo = g.out_w(), wo_vec = (wo + W - 1) / W * W, gy_plane = ho * wo_vec;
  const int64_t in_plane = g.in_h * g.in_w;
  // One image's share of the scratch: the group's padded input planes, then its padded grad_y planes.
  const int64_t x_image = cin_g * l.size(), gy_image = cout_g * gy_plane;
  const int64_t image_bytes = static_cast<int64_t>(sizeof(float)) * (x_image + gy_image);
  // Large maps: bands of rows whose grad_y rows and input rows (all of the group's channels) take ~32 KB (L1).
  // Small maps, or bands of under 4 rows (wide groups: ResNeXt's layer4 has 32 channels a group): whole images
  // per tile, up to ~512 KB of them (L2), so a pass still runs over many vectors.
  const int64_t chunk_budget = 512 * 1024, band_budget = 32 * 1024;
  const int64_t row_bytes =
      static_cast<int64_t>(sizeof(float)) * (cout_g * wo_vec + cin_g * g.stride_h * l.row_len());
  const bool whole_images = image_bytes <= 2 * band_budget || band_budget / row_bytes < 4;
  int64_t chunk = whole_images ? chunk_budget / image_bytes : 1;
  chunk = chunk < 1 ? 1 : chunk > g.batch ? g.batch : chunk;
  const int64_t band_rows = whole_images ? ho : band_budget / row_bytes;
  const TapOffsets<V> taps_of(g, l);
  const int64_t* tap_off = taps_of.off;
#pragma omp parallel if (!omp_in_parallel() && g.groups > 1)
  {
    // Images of one chunk side by side: [chunk][x planes], then [chunk][grad_y planes]. Only fill_padded writes
    // the x part (its padding stays zero).
    Buffer<V> scratch(chunk * x_image);
    Buffer<V> gy(chunk * gy_image);
    Buffer<V> sums(cout_g * cin_g * taps * W);  // one vector of partial sums per weight
#pragma omp for schedule(static)
    for (int64_t grp = 0; grp < g.groups; ++grp) {
      std::memset(sums.data, 0, sizeof(float) * cout_g * cin_g * taps * W);
      for (int64_t n0 = 0; n0 < g.batch; n0 += chunk) {
        const int64_t images = n0 + chunk <= g.batch ? chunk : g.batch - n0;
        for (int64_t img = 0; img < images; ++img) {
          const int64_t n = n0 + img;
          for (int64_t ic = 0; ic < cin_g; ++ic)
            fill_padded<V>(g, l, x + (n * g.in_channels + grp * cin_g + ic) * in_plane,
                           scratch.data + img * x_image + ic * l.size());
          copy_padded_rows<V>(grad_y + (n * g.out_channels + grp * cout_g) * ho * wo, cout_g, ho, wo, wo_vec,
                              gy.data + img * gy_image);
        }
        for (int64_t oh0 = 0; oh0 < ho; oh0 += band_rows) {
          const WeightTile tile{images, oh0, oh0 + band_rows < ho ? oh0 + band_rows : ho, x_image, gy_image};
          int64_t oc0 = 0;
          auto run = [&](auto ocb) {
            constexpr int OCB = decltype(ocb)::value;
            for (int64_t ic = 0; ic < cin_g; ++ic) {
              float* s = sums.data + (oc0 * cin_g + ic) * taps * W;
              const float* xs = scratch.data + ic * l.size();
              const float* gyo = gy.data + oc0 * gy_plane;
              int64_t t = 0;
              for (; t + TB <= taps; t += TB)
                grouped_weight_block<V, OCB, TB>(l, g.stride_h, tile, wo_vec, gyo, gy_plane, xs, tap_off + t,
                                                 s + t * W, cin_g * taps * W);
              if constexpr (TB > 3) {
                for (; t + 3 <= taps; t += 3)
                  grouped_weight_block<V, OCB, 3>(l, g.stride_h, tile, wo_vec, gyo, gy_plane, xs, tap_off + t,
                                                  s + t * W, cin_g * taps * W);
              }
              for (; t < taps; ++t)
                grouped_weight_block<V, OCB, 1>(l, g.stride_h, tile, wo_vec, gyo, gy_plane, xs, tap_off + t,
                                                s + t * W, cin_g * taps * W);
            }
            oc0 += OCB;
          };
          while (oc0 + 4 <= cout_g) run(std::integral_constant<int, 4>{});
          if (oc0 + 2 <= cout_g) run(std::integral_constant<int, 2>{});
          if (oc0 < cout_g) run(std::integral_constant<int, 1>{});
        }
      }
      float* gw = grad_w + grp * cout_g * cin_g * taps;
      for (int64_t i = 0; i < cout_g * cin_g * taps; ++i) gw[i] = V::hsum(V::loadu(sums.data + i * W));
    }
  }
}

}  // namespace omniloc::kernels::depthwise_detail
