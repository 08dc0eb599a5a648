// The depthwise kernels, written once against a thin vector type V and instantiated per ISA in
// conv2d_depthwise.cpp (scalar), conv2d_depthwise_avx2.cpp and conv2d_depthwise_avx512.cpp. Every function here
// is a template on V, and each V lives in its TU's anonymous namespace, so the linker can never merge an AVX-512
// instantiation into the AVX2 or scalar code. For the same reason the code uses no std:: templates (a
// std::vector<float> instantiated here could be the copy the linker keeps for everyone): buffers are Buffer<V>.
// Include only from those three files.
//
// V provides: width, reg, zero(), set1(f), loadu(p), storeu(p, r), fmadd(a, b, c) = a * b + c, add, max,
// hsum(r), deinterleave2(src, even, odd) (2 * width floats -> width even-indexed and width odd-indexed ones),
// and grouped_vectors (how many vectors of columns the grouped kernel keeps per output channel: its
// 4 x grouped_vectors accumulators must fit the register file).
//
// The layout trick: each input plane is copied into a scratch "padded plane" of H + 2 * pad_h rows. A row holds
// stride_w phases; phase ph, index j holds padded column q = j * stride_w + ph (input column q - pad_w, zero when
// outside). Output column ow of tap kw reads padded column q = ow * stride_w + kw * dilation_w, which is phase
// (kw * dilation_w) % stride_w, index ow + (kw * dilation_w) / stride_w: consecutive ow are consecutive floats
// for every stride, so each tap is one unaligned vector load and one FMA per width outputs, with no bounds checks.
#pragma once

#include <omp.h>

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <new>
#include <stdexcept>
#include <type_traits>

#include "engine/kernels/conv2d.h"

namespace omniloc::kernels::depthwise_detail {

// A zeroed, 64-byte aligned float buffer owned by one thread. The memory comes from a few per-thread blocks
// that only grow, so a warm inference pass allocates nothing here (the zeroing is per use, as before).
template <class V>
struct Buffer {
  float* data = nullptr;
  explicit Buffer(int64_t n) {
    const size_t bytes = (static_cast<size_t>(n) * sizeof(float) + 63) / 64 * 64 + 64;
    slot_ = acquire(bytes);
    data = slot_->data;
    std::memset(data, 0, bytes);
  }
  ~Buffer() { slot_->in_use = false; }
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;

 private:
  struct Slot {
    float* data = nullptr;
    size_t capacity = 0;
    bool in_use = false;
    ~Slot() { std::free(data); }
  };
  // At most four Buffers are alive at once on one thread (backward weight: taps, scratch, grad rows, sums).
  static Slot* acquire(size_t bytes) {
    static thread_local Slot slots[6];
    for (Slot& s : slots) {
      if (s.in_use) continue;
      if (s.capacity < bytes) {
        std::free(s.data);
        s.data = static_cast<float*>(std::aligned_alloc(64, bytes));
        s.capacity = s.data ? bytes : 0;
        if (!s.data) throw std::bad_alloc();
      }
      s.in_use = true;
      return &s;
    }
    throw std::logic_error("depthwise kernels: more than 6 scratch buffers alive on one thread");
  }
  Slot* slot_ = nullptr;
};

struct PaddedLayout {
  int64_t rows = 0;       // H + 2 * pad_h
  int64_t phases = 0;     // stride_w
  int64_t phase_len = 0;  // floats per phase
  int64_t row_len() const { return phases * phase_len; }
  int64_t size() const { return rows * row_len(); }
};

template <class V>
PaddedLayout padded_layout(const ConvGeometry& g) {
  PaddedLayout l;
  l.rows = g.in_h + 2 * g.pad_h;
  l.phases = g.stride_w;
  const int64_t wo_vec = (g.out_w() + V::width - 1) / V::width * V::width;
  const int64_t need_compute = wo_vec + (g.kernel_w - 1) * g.dilation_w / g.stride_w + 1;
  const int64_t need_input = (g.in_w + 2 * g.pad_w + g.stride_w - 1) / g.stride_w;
  const int64_t need = need_compute > need_input ? need_compute : need_input;
  l.phase_len = (need + V::width - 1) / V::width * V::width;
  return l;
}

// Copies plane x [H, W] into the padded, phase-split scratch. Every plane of one geometry writes the same
// interior positions, so the padding is zeroed once (Buffer starts zeroed) and never written: s must be a
// Buffer that only fill_padded writes.
template <class V>
void fill_padded(const ConvGeometry& g, const PaddedLayout& l, const float* x, float* s) {
  for (int64_t ih = 0; ih < g.in_h; ++ih) {
    float* row = s + (ih + g.pad_h) * l.row_len();
    const float* src = x + ih * g.in_w;
    if (l.phases == 1) {
      std::memcpy(row + g.pad_w, src, sizeof(float) * g.in_w);
    } else if (l.phases == 2) {
      // Stride 2 (the common strided case): even input columns go to one phase, odd ones to the other, a
      // vector-width of each per de-interleave.
      float* evens = row + (g.pad_w & 1) * l.phase_len + g.pad_w / 2;
      float* odds = row + (1 - (g.pad_w & 1)) * l.phase_len + (g.pad_w + 1) / 2;
      int64_t m = 0;
      for (; 2 * (m + V::width) <= g.in_w; m += V::width) V::deinterleave2(src + 2 * m, evens + m, odds + m);
      for (int64_t iw = 2 * m; iw < g.in_w; ++iw) {
        if (iw % 2) {
          odds[iw / 2] = src[iw];
        } else {
          evens[iw / 2] = src[iw];
        }
      }
    } else {
      // Walk (phase, index) alongside iw: no division per element.
      int64_t ph = g.pad_w % l.phases, j = g.pad_w / l.phases;
      for (int64_t iw = 0; iw < g.in_w; ++iw) {
        row[ph * l.phase_len + j] = src[iw];
        if (++ph == l.phases) ph = 0, ++j;
      }
    }
  }
}

// Where tap (kh, kw) starts in the scratch, relative to the output row's first padded row.
// (Kept as floats' worth of int64 in a Buffer: offsets are exact in int64 and the buffer is freed by RAII.)
template <class V>
void tap_offsets(const ConvGeometry& g, const PaddedLayout& l, int64_t* off) {
  for (int64_t kh = 0; kh < g.kernel_h; ++kh)
    for (int64_t kw = 0; kw < g.kernel_w; ++kw) {
      const int64_t q = kw * g.dilation_w;
      off[kh * g.kernel_w + kw] = kh * g.dilation_h * l.row_len() + (q % l.phases) * l.phase_len + q / l.phases;
    }
}

// ROWS consecutive output rows (stride_h 1), NV vectors from column ow. The rows read the same input rows one
// tap apart, so each loaded input vector feeds up to ROWS FMAs (the 7x7 kernels are bound by loads otherwise),
// and ROWS * NV independent accumulators hide the FMA latency on narrow maps too. `left` = outputs left in the
// row (the last vector may be partial: it goes through a small buffer). out = the first row's output at ow.
template <class V, int ROWS, int NV>
void row_block(const ConvGeometry& g, const PaddedLayout& l, const int64_t* tap_off, const float* base,
               const float* w, typename V::reg vb, bool relu, float* out, int64_t wo, int64_t ow, int64_t left) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  const int64_t span = (g.kernel_h - 1) * g.dilation_h + 1;  // input rows one output row reads
  R acc[ROWS][NV];
  for (int r = 0; r < ROWS; ++r)
    for (int v = 0; v < NV; ++v) acc[r][v] = vb;
  for (int64_t rel = 0; rel < span + ROWS - 1; ++rel) {
    // Output row r reads this input row with kernel row (rel - r) / dilation, when that is whole and in range.
    bool use[ROWS];
    const float* wr[ROWS];
    for (int r = 0; r < ROWS; ++r) {
      const int64_t d = rel - r;
      use[r] = d >= 0 && d < span && d % g.dilation_h == 0;
      wr[r] = w + (use[r] ? d / g.dilation_h : 0) * g.kernel_w;
    }
    const float* row = base + rel * l.row_len() + ow;
    for (int64_t kw = 0; kw < g.kernel_w; ++kw) {
      const float* p = row + tap_off[kw];  // tap_off[kw]: column offset of tap (0, kw)
      R x[NV];
      for (int v = 0; v < NV; ++v) x[v] = V::loadu(p + v * W);
      for (int r = 0; r < ROWS; ++r) {
        if (!use[r]) continue;
        const R wv = V::set1(wr[r][kw]);
        for (int v = 0; v < NV; ++v) acc[r][v] = V::fmadd(wv, x[v], acc[r][v]);
      }
    }
  }
  const R vz = V::zero();
  for (int r = 0; r < ROWS; ++r) {
    if (relu)
      for (int v = 0; v < NV; ++v) acc[r][v] = V::max(acc[r][v], vz);
    float* o = out + r * wo;
    if (NV * W <= left) {
      for (int v = 0; v < NV; ++v) V::storeu(o + v * W, acc[r][v]);
    } else {
      alignas(64) float tail[NV * W];  // only reached with NV == 1
      for (int v = 0; v < NV; ++v) V::storeu(tail + v * W, acc[r][v]);
      for (int64_t i = 0; i < left; ++i) o[i] = tail[i];
    }
  }
}

// Forward of one plane from its padded scratch s.
template <class V>
void forward_plane(const ConvGeometry& g, const PaddedLayout& l, const int64_t* tap_off, const float* s,
                   const float* w, float bias, bool relu, float* y) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  const int64_t ho = g.out_h(), wo = g.out_w(), taps = g.kernel_area();
  const R vb = V::set1(bias), vz = V::zero();
  alignas(64) float tail[V::width];
  int64_t oh = 0;
  if (g.stride_h == 1) {
    // Blocks of rows (row_block above): 2 rows x 4 vectors on wide maps, 4 rows x 2 or 1 vectors on narrow ones,
    // so there are always 8 or 4 accumulator chains.
    auto row_pass = [&](auto rows_c) {
      constexpr int ROWS = decltype(rows_c)::value;
      constexpr int WIDE_ROWS = ROWS < 2 ? ROWS : 2;
      const float* base = s + oh * l.row_len();
      float* out = y + oh * wo;
      int64_t ow = 0;
      for (; ow + 4 * W <= wo; ow += 4 * W)
        for (int r = 0; r < ROWS; r += WIDE_ROWS)
          row_block<V, WIDE_ROWS, 4>(g, l, tap_off, base + r * l.row_len(), w, vb, relu, out + r * wo + ow, wo,
                                     ow, wo - ow);
      for (; ow + 2 * W <= wo; ow += 2 * W)
        row_block<V, ROWS, 2>(g, l, tap_off, base, w, vb, relu, out + ow, wo, ow, wo - ow);
      for (; ow < wo; ow += W) row_block<V, ROWS, 1>(g, l, tap_off, base, w, vb, relu, out + ow, wo, ow, wo - ow);
      oh += ROWS;
    };
    while (oh + 4 <= ho) row_pass(std::integral_constant<int, 4>{});
    if (oh + 2 <= ho) row_pass(std::integral_constant<int, 2>{});
  }
  for (; oh < ho; ++oh) {
    const float* base = s + oh * g.stride_h * l.row_len();
    float* out = y + oh * wo;
    int64_t ow = 0;
    for (; ow + 4 * W <= wo; ow += 4 * W) {
      R a0 = vb, a1 = vb, a2 = vb, a3 = vb;
      for (int64_t t = 0; t < taps; ++t) {
        const R wv = V::set1(w[t]);
        const float* p = base + tap_off[t] + ow;
        a0 = V::fmadd(wv, V::loadu(p), a0);
        a1 = V::fmadd(wv, V::loadu(p + W), a1);
        a2 = V::fmadd(wv, V::loadu(p + 2 * W), a2);
        a3 = V::fmadd(wv, V::loadu(p + 3 * W), a3);
      }
      if (relu) {
        a0 = V::max(a0, vz), a1 = V::max(a1, vz), a2 = V::max(a2, vz), a3 = V::max(a3, vz);
      }
      V::storeu(out + ow, a0);
      V::storeu(out + ow + W, a1);
      V::storeu(out + ow + 2 * W, a2);
      V::storeu(out + ow + 3 * W, a3);
    }
    for (; ow < wo; ow += W) {
      R a = vb;
      for (int64_t t = 0; t < taps; ++t) a = V::fmadd(V::set1(w[t]), V::loadu(base + tap_off[t] + ow), a);
      if (relu) a = V::max(a, vz);
      if (ow + W <= wo) {
        V::storeu(out + ow, a);
      } else {
        V::storeu(tail, a);
        for (int64_t i = 0; ow + i < wo; ++i) out[ow + i] = tail[i];
      }
    }
  }
}

// Below this many multiply-adds a depthwise forward stays on one thread: waking the second costs about what
// ~2^18 of these memory-bound MACs take (MobileNetV3-L's late 4x16 and 8x32 layers).
constexpr int64_t kParallelMinMacs = int64_t(1) << 18;

template <class V>
void forward(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y, bool relu) {
  const PaddedLayout l = padded_layout<V>(g);
  const int64_t planes = g.batch * g.in_channels, c_n = g.in_channels;
  const int64_t in_plane = g.in_h * g.in_w, out_plane = g.out_h() * g.out_w(), taps = g.kernel_area();
  Buffer<V> tap_buf(2 * taps);  // int64 offsets, two floats each
  int64_t* tap_off = reinterpret_cast<int64_t*>(tap_buf.data);
  tap_offsets<V>(g, l, tap_off);
#pragma omp parallel if (!omp_in_parallel() && planes > 1 && planes * out_plane * taps >= kParallelMinMacs)
  {
    Buffer<V> scratch(l.size());
#pragma omp for schedule(static)
    for (int64_t p = 0; p < planes; ++p) {
      const int64_t c = p % c_n;
      fill_padded<V>(g, l, x + p * in_plane, scratch.data);
      forward_plane<V>(g, l, tap_off, scratch.data, w + c * taps, bias ? bias[c] : 0.0f, relu,
                       y + p * out_plane);
    }
  }
}

// grad_x of one plane: scatter every tap into the padded scratch (the same layout read backwards, so every
// update is a contiguous vector read-modify-write), then copy the interior out.
template <class V>
void backward_input(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  const PaddedLayout l = padded_layout<V>(g);
  const int64_t planes = g.batch * g.in_channels, c_n = g.in_channels;
  const int64_t ho = g.out_h(), wo = g.out_w(), taps = g.kernel_area();
  const int64_t wo_vec = (wo + W - 1) / W * W;
#pragma omp parallel if (!omp_in_parallel() && planes > 1)
  {
    Buffer<V> scratch(l.size());
    Buffer<V> gy_row(wo_vec);
#pragma omp for schedule(static)
    for (int64_t p = 0; p < planes; ++p) {
      const float* wc = w + (p % c_n) * taps;
      float* s = scratch.data;
      std::memset(s, 0, sizeof(float) * l.size());
      for (int64_t oh = 0; oh < ho; ++oh) {
        // A zero-padded copy of the grad_y row, so the last vector never reads past the plane.
        std::memcpy(gy_row.data, grad_y + (p * ho + oh) * wo, sizeof(float) * wo);
        for (int64_t kh = 0; kh < g.kernel_h; ++kh) {
          float* row = s + (oh * g.stride_h + kh * g.dilation_h) * l.row_len();
          for (int64_t kw = 0; kw < g.kernel_w; ++kw) {
            const int64_t q = kw * g.dilation_w;
            float* dst = row + (q % l.phases) * l.phase_len + q / l.phases;
            const R wv = V::set1(wc[kh * g.kernel_w + kw]);
            for (int64_t ow = 0; ow < wo_vec; ow += W)
              V::storeu(dst + ow, V::fmadd(wv, V::loadu(gy_row.data + ow), V::loadu(dst + ow)));
          }
        }
      }
      float* gx = grad_x + p * g.in_h * g.in_w;
      for (int64_t ih = 0; ih < g.in_h; ++ih) {
        const float* row = s + (ih + g.pad_h) * l.row_len();
        float* out = gx + ih * g.in_w;
        if (l.phases == 1) {
          std::memcpy(out, row + g.pad_w, sizeof(float) * g.in_w);
          continue;
        }
        int64_t ph = g.pad_w % l.phases, j = g.pad_w / l.phases;
        for (int64_t iw = 0; iw < g.in_w; ++iw) {
          out[iw] = row[ph * l.phase_len + j];
          if (++ph == l.phases) ph = 0, ++j;
        }
      }
    }
  }
}

// grad_w[c] = sum over images and pixels of grad_y * shifted x; threads over channels so every sum has one
// owner (deterministic, no atomics).
template <class V>
void backward_weight(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  const PaddedLayout l = padded_layout<V>(g);
  const int64_t c_n = g.in_channels, ho = g.out_h(), wo = g.out_w(), taps = g.kernel_area();
  const int64_t wo_vec = (wo + W - 1) / W * W;
#pragma omp parallel if (!omp_in_parallel() && c_n > 1)
  {
    Buffer<V> scratch(l.size());
    Buffer<V> gy(ho * wo_vec);
    Buffer<V> acc(taps * W);  // one vector of partial sums per tap
#pragma omp for schedule(static)
    for (int64_t c = 0; c < c_n; ++c) {
      std::memset(acc.data, 0, sizeof(float) * taps * W);
      for (int64_t n = 0; n < g.batch; ++n) {
        const int64_t p = n * c_n + c;
        fill_padded<V>(g, l, x + p * g.in_h * g.in_w, scratch.data);
        for (int64_t oh = 0; oh < ho; ++oh)
          std::memcpy(gy.data + oh * wo_vec, grad_y + (p * ho + oh) * wo, sizeof(float) * wo);
        for (int64_t kh = 0; kh < g.kernel_h; ++kh)
          for (int64_t kw = 0; kw < g.kernel_w; ++kw) {
            const int64_t q = kw * g.dilation_w;
            const int64_t off = kh * g.dilation_h * l.row_len() + (q % l.phases) * l.phase_len + q / l.phases;
            float* acc_t = acc.data + (kh * g.kernel_w + kw) * W;
            R a = V::loadu(acc_t);
            for (int64_t oh = 0; oh < ho; ++oh) {
              const float* src = scratch.data + oh * g.stride_h * l.row_len() + off;
              const float* gr = gy.data + oh * wo_vec;
              for (int64_t ow = 0; ow < wo_vec; ow += W) a = V::fmadd(V::loadu(gr + ow), V::loadu(src + ow), a);
            }
            V::storeu(acc_t, a);
          }
      }
      for (int64_t t = 0; t < taps; ++t) grad_w[c * taps + t] = V::hsum(V::loadu(acc.data + t * W));
    }
  }
}

// ---- grouped convolution (ResNeXt: 64 groups of 4..32 channels), forward --------------------------------------
// Per (image, group): the group's input planes go to padded scratches as above; then for blocks of OCB output
// channels x NV vectors of output columns, every (input channel, tap) loads NV input vectors once and feeds
// OCB * NV accumulators (OCB broadcast weights). Per-group GEMMs would have M = Cout_g = 4..32 rows, far below
// the GEMM micro-tile; this keeps all FMAs useful.
template <class V, int OCB, int NV>
void grouped_block(const ConvGeometry& g, const PaddedLayout& l, const int64_t* tap_off, const float* scratch,
                   const float* const* wrow, const float* bias, bool relu, float* const* out, int64_t oh,
                   int64_t ow, int64_t left) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  const int64_t cin_g = g.in_per_group(), taps = g.kernel_area();
  R acc[OCB][NV];
  for (int o = 0; o < OCB; ++o)
    for (int v = 0; v < NV; ++v) acc[o][v] = V::set1(bias ? bias[o] : 0.0f);
  for (int64_t ic = 0; ic < cin_g; ++ic) {
    const float* base = scratch + ic * l.size() + oh * g.stride_h * l.row_len() + ow;
    for (int64_t t = 0; t < taps; ++t) {
      const float* p = base + tap_off[t];
      R xv[NV];
      for (int v = 0; v < NV; ++v) xv[v] = V::loadu(p + v * W);
      for (int o = 0; o < OCB; ++o) {
        const R wv = V::set1(wrow[o][ic * taps + t]);
        for (int v = 0; v < NV; ++v) acc[o][v] = V::fmadd(wv, xv[v], acc[o][v]);
      }
    }
  }
  const R vz = V::zero();
  for (int o = 0; o < OCB; ++o) {
    if (relu)
      for (int v = 0; v < NV; ++v) acc[o][v] = V::max(acc[o][v], vz);
    if (NV * W <= left) {
      for (int v = 0; v < NV; ++v) V::storeu(out[o] + ow + v * W, acc[o][v]);
    } else {
      alignas(64) float tail[NV * W];
      for (int v = 0; v < NV; ++v) V::storeu(tail + v * W, acc[o][v]);
      for (int64_t i = 0; i < left; ++i) out[o][ow + i] = tail[i];
    }
  }
}

template <class V, int OCB>
void grouped_rows(const ConvGeometry& g, const PaddedLayout& l, const int64_t* tap_off, const float* scratch,
                  const float* w_oc, const float* bias, bool relu, float* y_oc) {
  constexpr int64_t W = V::width;
  constexpr int NV = V::grouped_vectors;
  const int64_t ho = g.out_h(), wo = g.out_w(), wsize = g.in_per_group() * g.kernel_area();
  const float* wrow[OCB];
  float* out[OCB];
  for (int64_t oh = 0; oh < ho; ++oh) {
    for (int o = 0; o < OCB; ++o) wrow[o] = w_oc + o * wsize, out[o] = y_oc + (o * ho + oh) * wo;
    int64_t ow = 0;
    for (; ow + NV * W <= wo; ow += NV * W)
      grouped_block<V, OCB, NV>(g, l, tap_off, scratch, wrow, bias, relu, out, oh, ow, wo - ow);
    for (; ow < wo; ow += W) grouped_block<V, OCB, 1>(g, l, tap_off, scratch, wrow, bias, relu, out, oh, ow, wo - ow);
  }
}

template <class V>
void grouped_forward(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y,
                     bool relu) {
  const PaddedLayout l = padded_layout<V>(g);
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), taps = g.kernel_area();
  const int64_t in_plane = g.in_h * g.in_w, out_plane = g.out_h() * g.out_w();
  const int64_t tasks = g.batch * g.groups;
  Buffer<V> tap_buf(2 * taps);  // int64 offsets, two floats each
  int64_t* tap_off = reinterpret_cast<int64_t*>(tap_buf.data);
  tap_offsets<V>(g, l, tap_off);
#pragma omp parallel if (!omp_in_parallel() && tasks > 1)
  {
    Buffer<V> scratch(cin_g * l.size());
#pragma omp for schedule(static)
    for (int64_t task = 0; task < tasks; ++task) {
      const int64_t n = task / g.groups, grp = task % g.groups;
      for (int64_t ic = 0; ic < cin_g; ++ic)
        fill_padded<V>(g, l, x + (n * g.in_channels + grp * cin_g + ic) * in_plane, scratch.data + ic * l.size());
      int64_t oc = 0;
      auto run = [&](auto ocb) {
        constexpr int OCB = decltype(ocb)::value;
        const int64_t c = grp * cout_g + oc;
        grouped_rows<V, OCB>(g, l, tap_off, scratch.data, w + c * cin_g * taps, bias ? bias + c : nullptr, relu,
                             y + (n * g.out_channels + c) * out_plane);
        oc += OCB;
      };
      while (oc + 4 <= cout_g) run(std::integral_constant<int, 4>{});
      if (oc + 2 <= cout_g) run(std::integral_constant<int, 2>{});
      if (oc < cout_g) run(std::integral_constant<int, 1>{});
    }
  }
}

}  // namespace omniloc::kernels::depthwise_detail
