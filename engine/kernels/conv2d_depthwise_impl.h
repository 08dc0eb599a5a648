// The depthwise kernels, written once against a thin vector type V and instantiated per ISA in
// conv2d_depthwise.cpp (scalar), conv2d_depthwise_avx2.cpp and conv2d_depthwise_avx512.cpp. Every function here
// is a template on V, and each V lives in its TU's anonymous namespace, so the linker can never merge an AVX-512
// instantiation into the AVX2 or scalar code. For the same reason the code uses no std:: templates (a
// std::vector<float> instantiated here could be the copy the linker keeps for everyone): buffers are Buffer<V>.
// Include only from those three files. The backward kernels are in conv2d_depthwise_backward_impl.h.
//
// V provides: width, reg, zero(), set1(f), loadu(p), storeu(p, r), fmadd(a, b, c) = a * b + c, add, mul, div,
// max, min (the activations, conv2d_pointwise_activation.h),
// hsum(r), deinterleave2(src, even, odd) (2 * width floats -> width even-indexed and width odd-indexed ones;
// also on registers: deinterleave2(a, b, even, odd)),
// interleave2(even, odd, dst) (its inverse),
// and grouped_vectors (how many vectors of columns the grouped kernels of conv2d_grouped_impl.h keep per
// channel: their 4 x grouped_vectors accumulators must fit the register file).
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

#include "engine/balanced_range.h"
#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_pointwise_activation.h"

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

// Copies one input row src [W] into padded row `row` (its interior; the padding is never written). Also the
// fused expansion + depthwise kernel's (conv2d_expand_depthwise_impl.h) way into its band of padded rows.
template <class V>
void fill_padded_row(const ConvGeometry& g, const PaddedLayout& l, const float* src, float* row) {
  if (l.phases == 1) {
    // Whole vectors, then the tail element by element (the padding right of the row must stay zero); on the
    // small late maps a call to memcpy per 16-float row costs more than the copy.
    float* dst = row + g.pad_w;
    int64_t iw = 0;
    for (; iw + V::width <= g.in_w; iw += V::width) V::storeu(dst + iw, V::loadu(src + iw));
    for (; iw < g.in_w; ++iw) dst[iw] = src[iw];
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

// Copies plane x [H, W] into the padded, phase-split scratch. Every plane of one geometry writes the same
// interior positions, so the padding is zeroed once (Buffer starts zeroed) and never written: s must be a
// Buffer that only fill_padded writes.
template <class V>
void fill_padded(const ConvGeometry& g, const PaddedLayout& l, const float* x, float* s) {
  for (int64_t ih = 0; ih < g.in_h; ++ih)
    fill_padded_row<V>(g, l, x + ih * g.in_w, s + (ih + g.pad_h) * l.row_len());
}

// The inverse of fill_padded: the interior of padded plane s back to plane x [H, W] (grad input).
template <class V>
void copy_out_padded(const ConvGeometry& g, const PaddedLayout& l, const float* s, float* x) {
  for (int64_t ih = 0; ih < g.in_h; ++ih) {
    const float* row = s + (ih + g.pad_h) * l.row_len();
    float* dst = x + ih * g.in_w;
    if (l.phases == 1) {
      std::memcpy(dst, row + g.pad_w, sizeof(float) * g.in_w);
    } else if (l.phases == 2) {
      const float* evens = row + (g.pad_w & 1) * l.phase_len + g.pad_w / 2;
      const float* odds = row + (1 - (g.pad_w & 1)) * l.phase_len + (g.pad_w + 1) / 2;
      int64_t m = 0;
      for (; 2 * (m + V::width) <= g.in_w; m += V::width) V::interleave2(evens + m, odds + m, dst + 2 * m);
      for (int64_t iw = 2 * m; iw < g.in_w; ++iw) dst[iw] = iw % 2 ? odds[iw / 2] : evens[iw / 2];
    } else {
      int64_t ph = g.pad_w % l.phases, j = g.pad_w / l.phases;
      for (int64_t iw = 0; iw < g.in_w; ++iw) {
        dst[iw] = row[ph * l.phase_len + j];
        if (++ph == l.phases) ph = 0, ++j;
      }
    }
  }
}

// Where tap (kh, kw) starts in the scratch, relative to the output row's first padded row: off[kh * Kw + kw].
// (Kept as floats' worth of int64 in a Buffer: offsets are exact in int64 and the buffer is freed by RAII.)
template <class V>
struct TapOffsets {
  Buffer<V> buf;
  const int64_t* off;
  TapOffsets(const ConvGeometry& g, const PaddedLayout& l) : buf(2 * g.kernel_area()) {
    int64_t* o = reinterpret_cast<int64_t*>(buf.data);
    for (int64_t kh = 0; kh < g.kernel_h; ++kh)
      for (int64_t kw = 0; kw < g.kernel_w; ++kw) {
        const int64_t q = kw * g.dilation_w;
        o[kh * g.kernel_w + kw] = kh * g.dilation_h * l.row_len() + (q % l.phases) * l.phase_len + q / l.phases;
      }
    off = o;
  }
};

// ROWS consecutive output rows (stride_h 1), NV vectors from column ow. The rows read the same input rows one
// tap apart, so each loaded input vector feeds up to ROWS FMAs (the 7x7 kernels are bound by loads otherwise),
// and ROWS * NV independent accumulators hide the FMA latency on narrow maps too; with one vector per row the
// kernel rows alternate between two sets of accumulators (8 chains, not 4, on the 4x16 maps). `left` = outputs
// left in the row (the last vector may be partial: it goes through a small buffer). out = the first row's output
// at ow. KH, KW > 0: the kernel's size at compile time (dilation_h 1), so the loops unroll and which row uses
// which kernel row is decided by the compiler; 0: read from g.
template <class V, int ROWS, int NV, int KH = 0, int KW = 0>
void row_block(const ConvGeometry& g, const PaddedLayout& l, const int64_t* tap_off, const float* base,
               const float* w, typename V::reg vb, ConvActivation act, float* out, int64_t wo, int64_t ow,
               int64_t left) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  constexpr bool fixed = KH > 0 && KW > 0;
  constexpr int SETS = fixed && NV == 1 ? 2 : 1;
  const int64_t kernel_w = fixed ? KW : g.kernel_w, dil_h = fixed ? 1 : g.dilation_h;
  const int64_t span = fixed ? KH : (g.kernel_h - 1) * g.dilation_h + 1;  // input rows one output row reads
  const int64_t row_len = l.row_len();
  R acc[SETS][ROWS][NV];
#pragma GCC unroll 4
  for (int r = 0; r < ROWS; ++r)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) {
      acc[0][r][v] = vb;
      if constexpr (SETS == 2) acc[SETS - 1][r][v] = V::zero();
    }
#pragma GCC unroll 16
  for (int64_t rel = 0; rel < span + ROWS - 1; ++rel) {
    // Output row r reads this input row with kernel row (rel - r) / dilation, when that is whole and in range.
    bool use[ROWS];
    const float* wr[ROWS];
    int set[ROWS];
    for (int r = 0; r < ROWS; ++r) {
      const int64_t d = rel - r;
      if constexpr (fixed) {
        use[r] = d >= 0 && d < KH;
        wr[r] = w + (use[r] ? d : 0) * KW;
        set[r] = static_cast<int>(d & 1) & (SETS - 1);
      } else {
        use[r] = d >= 0 && d < span && d % dil_h == 0;
        wr[r] = w + (use[r] ? d / dil_h : 0) * kernel_w;
        set[r] = 0;
      }
    }
    const float* row = base + rel * row_len + ow;
#pragma GCC unroll 8
    for (int64_t kw = 0; kw < kernel_w; ++kw) {
      const float* p = row + tap_off[kw];  // tap_off[kw]: column offset of tap (0, kw)
      R x[NV];
      for (int v = 0; v < NV; ++v) x[v] = V::loadu(p + v * W);
      for (int r = 0; r < ROWS; ++r) {
        if (!use[r]) continue;
        const R wv = V::set1(wr[r][kw]);
        for (int v = 0; v < NV; ++v) acc[set[r]][r][v] = V::fmadd(wv, x[v], acc[set[r]][r][v]);
      }
    }
  }
  // The activation as a compile-time constant (conv2d_pointwise_activation.h: no switch per vector, so the
  // accumulators need not go through the stack).
  conv_activation_detail::with_activation(act, [&](auto a) {
    constexpr ConvActivation A = decltype(a)::value;
#pragma GCC unroll 4
    for (int r = 0; r < ROWS; ++r) {
      R res[NV];
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) {
        res[v] = acc[0][r][v];
        if constexpr (SETS == 2) res[v] = V::add(res[v], acc[SETS - 1][r][v]);
        res[v] = conv_activation_detail::apply_static<V, A>(res[v]);
      }
      float* o = out + r * wo;
      if (NV * W <= left) {
#pragma GCC unroll 4
        for (int v = 0; v < NV; ++v) V::storeu(o + v * W, res[v]);
      } else {
        alignas(64) float tail[NV * W];  // only reached with NV == 1
        for (int v = 0; v < NV; ++v) V::storeu(tail + v * W, res[v]);
        for (int64_t i = 0; i < left; ++i) o[i] = tail[i];
      }
    }
  });
}

// Forward of one plane from its padded scratch s.
template <class V, int KH = 0, int KW = 0>
void forward_plane(const ConvGeometry& g, const PaddedLayout& l, const int64_t* tap_off, const float* s,
                   const float* w, float bias, ConvActivation act, float* y) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  const int64_t ho = g.out_h(), wo = g.out_w(), taps = g.kernel_area();
  const R vb = V::set1(bias);
  alignas(64) float tail[V::width];
  int64_t oh = 0;
  if (g.stride_h == 1) {
    // Blocks of rows (row_block above): 2 (AVX2) or 4 rows x 4 vectors on wide maps, 4 rows x 2 or 1 vectors on
    // narrow ones, so there are always at least 8 or 4 accumulator chains.
    auto row_pass = [&](auto rows_c) {
      constexpr int ROWS = decltype(rows_c)::value;
      // On AVX-512 (32 registers) the 3x3 and 5x5 kernels take 4 rows x 4 vectors at a time (each loaded vector
      // feeds up to 4 rows' FMAs: the unaligned loads were the limit) and the 7x7 kernel 4 rows x 2 vectors (with
      // 4 x 4 its 49 broadcast weights spilled the accumulators; measured 1.1-1.3x on each side, bench_conv).
      constexpr bool avx512 = W == 16;
      constexpr int WIDE_MAX = avx512 && KW > 0 && KW <= 5 ? 4 : 2;
      constexpr bool four_vectors = !(avx512 && KW == 7);
      constexpr int WIDE_ROWS = ROWS < WIDE_MAX ? ROWS : WIDE_MAX;
      const float* base = s + oh * l.row_len();
      float* out = y + oh * wo;
      int64_t ow = 0;
      if constexpr (four_vectors) {
        for (; ow + 4 * W <= wo; ow += 4 * W)
          for (int r = 0; r < ROWS; r += WIDE_ROWS)
            row_block<V, WIDE_ROWS, 4, KH, KW>(g, l, tap_off, base + r * l.row_len(), w, vb, act, out + r * wo + ow,
                                               wo, ow, wo - ow);
      }
      for (; ow + 2 * W <= wo; ow += 2 * W)
        row_block<V, ROWS, 2, KH, KW>(g, l, tap_off, base, w, vb, act, out + ow, wo, ow, wo - ow);
      for (; ow < wo; ow += W)
        row_block<V, ROWS, 1, KH, KW>(g, l, tap_off, base, w, vb, act, out + ow, wo, ow, wo - ow);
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
      a0 = conv_activation_detail::apply<V>(act, a0), a1 = conv_activation_detail::apply<V>(act, a1);
      a2 = conv_activation_detail::apply<V>(act, a2), a3 = conv_activation_detail::apply<V>(act, a3);
      V::storeu(out + ow, a0);
      V::storeu(out + ow + W, a1);
      V::storeu(out + ow + 2 * W, a2);
      V::storeu(out + ow + 3 * W, a3);
    }
    for (; ow < wo; ow += W) {
      R a = vb;
      for (int64_t t = 0; t < taps; ++t) a = V::fmadd(V::set1(w[t]), V::loadu(base + tap_off[t] + ow), a);
      a = conv_activation_detail::apply<V>(act, a);
      if (ow + W <= wo) {
        V::storeu(out + ow, a);
      } else {
        V::storeu(tail, a);
        for (int64_t i = 0; ow + i < wo; ++i) out[ow + i] = tail[i];
      }
    }
  }
}

// Narrow maps (rows of at most a few vectors: the 4x16 and 16x64 maps of the late stages on AVX-512). A plane
// of 64 to 1024 outputs is too little work for the padded scratch: filling it cost a large part of the
// convolution, and the taps' unaligned loads were the limit. Instead each input row is loaded once (the last
// vector masked, so lanes past the row are zero), and the K column taps are two-source lane permutes of
// neighbouring vectors (a vector of zeros beyond either end stands for the padding), so nothing is copied and
// nothing is bounds-checked. Only where V has two-source permutes (AVX-512: V::narrow_rows); stride 1,
// dilation 1, a KxK kernel known at compile time, horizontal padding below one vector.
template <class V>
concept HasNarrowRows = requires { V::narrow_rows; };

// OMNILOC_DEPTHWISE_NARROW=0 sends the narrow maps through the padded-plane kernels too (A/B; the same sums in
// another order);
// OMNILOC_DEPTHWISE_NARROW=N (1..4) takes rows of up to N vectors; by default kNarrowMaxVectors.
constexpr int kNarrowMaxVectors = 4;
inline int narrow_max_vectors() {
  static const int n = [] {
    const char* v = std::getenv("OMNILOC_DEPTHWISE_NARROW");
    if (!v || v[0] < '0' || v[0] > '4' || v[1] != '\0') return kNarrowMaxVectors;
    return v[0] - '0';
  }();
  return n;
}

template <class V>
int64_t narrow_vectors(const ConvGeometry& g) {
  if constexpr (HasNarrowRows<V>) {
    const int64_t in_vectors = (g.in_w + V::width - 1) / V::width;
    const int64_t out_vectors = (g.out_w() + V::width - 1) / V::width;
    const bool fits = g.stride_h == 1 && g.stride_w == 1 && g.dilation_h == 1 && g.dilation_w == 1 &&
                      g.kernel_h == g.kernel_w && (g.kernel_h == 3 || g.kernel_h == 5 || g.kernel_h == 7) &&
                      g.pad_w < V::width && g.pad_w < g.kernel_w && g.pad_h < g.kernel_h;
    const int64_t n = in_vectors > out_vectors ? in_vectors : out_vectors;
    // Measured (bench_conv, one thread): one vector per row always wins (1.3-1.9x); wider rows win for 5x5 and
    // 7x7 up to 20 vector-taps per row (5x5 at 16x64 1.1x, 7x7 at 8x32 1.25x), and lose for 3x3 (the padded
    // kernel's 4-row blocks are load-efficient enough there: 0.7x) and 7x7 at 16x64 (registers spill: 0.7x).
    const bool pays = n == 1 || (g.kernel_h >= 5 && n * g.kernel_h <= 20);
    return fits && pays && n <= narrow_max_vectors() ? n : 0;
  } else {
    (void)g;
    return 0;
  }
}

// Stride 2 onto a one-vector output row (MobileNetV3's and EfficientNetV2's last downsampling, 8x32 -> 4x16):
// the input row is two vectors, and output lane i of tap kw is lane 2 i + kw - pad_w of the pair.
template <class V>
bool narrow_stride2_fits(const ConvGeometry& g) {
  if constexpr (HasNarrowRows<V>) {
    return g.stride_h == 2 && g.stride_w == 2 && g.dilation_h == 1 && g.dilation_w == 1 &&
           g.kernel_h == g.kernel_w && (g.kernel_h == 3 || g.kernel_h == 5 || g.kernel_h == 7) &&
           g.in_w <= 2 * V::width && g.out_w() <= V::width && g.pad_w < g.kernel_w && g.pad_h < g.kernel_h &&
           narrow_max_vectors() >= 1;
  } else {
    (void)g;
    return false;
  }
}

// The input rows [first, end) that output rows [oh0, oh0 + rows) of a K-row kernel at stride S read (row oh
// reads S oh - pad_h .. S oh - pad_h + K - 1, kernel row ih - S oh + pad_h), clipped to the map.
struct InputRows {
  int64_t first, end;
};
inline InputRows narrow_input_rows(const ConvGeometry& g, int64_t oh0, int64_t rows, int64_t k, int64_t s) {
  const int64_t first = s * oh0 - g.pad_h, end = s * (oh0 + rows - 1) - g.pad_h + k;
  return {first < 0 ? 0 : first, end < g.in_h ? end : g.in_h};
}

// The planes [p_begin, p_end) of a narrow layer with one output vector per row, stride S (1 or 2): a permute
// whose mask zeroes the lanes outside the row, all K shifted rows first, then each output row's K FMAs
// (measured 1.1-1.2x faster than the general form below with NV = 1).
template <class V, int K, int S = 1>
void forward_narrow_row_planes(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y,
                               ConvActivation act, int64_t p_begin, int64_t p_end) {
  using R = typename V::reg;
  constexpr int RB = 4;
  constexpr int64_t W = V::width;
  const int64_t in_h = g.in_h, in_w = g.in_w, ho = g.out_h(), wo = g.out_w(), c_n = g.in_channels;
  const int64_t in_plane = in_h * in_w, out_plane = ho * wo;
  typename V::lane_shift shift[K];
  for (int kw = 0; kw < K; ++kw) shift[kw] = V::make_lane_shift(kw - g.pad_w, S, in_w, wo);
  const int64_t first_w = in_w < W ? in_w : W, second_w = in_w - first_w;
  for (int64_t p = p_begin; p < p_end; ++p) {
    const int64_t c = p % c_n;
    const float* xp = x + p * in_plane;
    const float* wp = w + c * K * K;
    float* yp = y + p * out_plane;
    const R vb = V::set1(bias ? bias[c] : 0.0f);
    for (int64_t oh0 = 0; oh0 < ho; oh0 += RB) {
      const int64_t rows = ho - oh0 < RB ? ho - oh0 : RB;
      R acc[RB];
      for (int r = 0; r < RB; ++r) acc[r] = vb;
      const InputRows in_rows = narrow_input_rows(g, oh0, rows, K, S);
      for (int64_t ih = in_rows.first; ih < in_rows.end; ++ih) {
        R xs[K];
        if constexpr (S == 1) {
          const R row = V::load_first(xp + ih * in_w, in_w);
          for (int kw = 0; kw < K; ++kw) xs[kw] = V::apply_lane_shift(row, shift[kw]);
        } else {
          const R lo = V::load_first(xp + ih * in_w, first_w);
          const R hi = second_w > 0 ? V::load_first(xp + ih * in_w + W, second_w) : V::zero();
          for (int kw = 0; kw < K; ++kw) xs[kw] = V::apply_lane_shift2(lo, hi, shift[kw]);
        }
        for (int r = 0; r < RB; ++r) {
          const int64_t kh = ih - S * (oh0 + r) + g.pad_h;
          if (r >= rows || kh < 0 || kh >= K) continue;
          const float* wr = wp + kh * K;
          for (int kw = 0; kw < K; ++kw) acc[r] = V::fmadd(V::set1(wr[kw]), xs[kw], acc[r]);
        }
      }
      for (int r = 0; r < rows; ++r)
        V::store_first(yp + (oh0 + r) * wo, conv_activation_detail::apply<V>(act, acc[r]), wo);
    }
  }
}

// The planes [p_begin, p_end) of a narrow layer whose rows are NV >= 2 vectors. Output rows go in blocks of four:
// every input row the block reads is loaded and permuted once per tap column and feeds each of the block's rows
// that uses it (up to K of them).
template <class V, int K, int NV>
void forward_narrow_planes(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y,
                           ConvActivation act, int64_t p_begin, int64_t p_end) {
  using R = typename V::reg;
  constexpr int RB = 4;
  constexpr int64_t W = V::width;
  const int64_t in_h = g.in_h, in_w = g.in_w, ho = g.out_h(), wo = g.out_w(), c_n = g.in_channels;
  const int64_t in_plane = in_h * in_w, out_plane = ho * wo;
  // Output lane i of vector v, tap kw reads input column v * W + i + s, s = kw - pad_w: lane i + s of the
  // pair (v, v + 1) when s >= 0, lane i + s + W of the pair (v - 1, v) when s < 0.
  typename V::lane_index index[K];
  for (int kw = 0; kw < K; ++kw) {
    const int64_t sh = kw - g.pad_w;
    index[kw] = V::make_lane_index(sh >= 0 ? sh : sh + W);
  }
  int64_t last_in = in_w - (NV - 1) * W;  // lanes of the last loaded vector
  if (last_in > W) last_in = W;
  const int64_t in_vectors = (in_w + W - 1) / W;
  for (int64_t p = p_begin; p < p_end; ++p) {
    const int64_t c = p % c_n;
    const float* xp = x + p * in_plane;
    const float* wp = w + c * K * K;
    float* yp = y + p * out_plane;
    const R vb = V::set1(bias ? bias[c] : 0.0f);
    for (int64_t oh0 = 0; oh0 < ho; oh0 += RB) {
      const int64_t rows = ho - oh0 < RB ? ho - oh0 : RB;
      R acc[RB][NV];
      for (int r = 0; r < RB; ++r)
        for (int v = 0; v < NV; ++v) acc[r][v] = vb;
      const InputRows in_rows = narrow_input_rows(g, oh0, rows, K, 1);
      for (int64_t ih = in_rows.first; ih < in_rows.end; ++ih) {
        // xv[0] and xv[NV + 1] are the zeros left and right of the row.
        R xv[NV + 2];
        xv[0] = V::zero();
        for (int v = 0; v < NV; ++v) {
          if (v + 1 < in_vectors) {
            xv[v + 1] = V::loadu(xp + ih * in_w + v * W);
          } else if (v + 1 == in_vectors) {
            xv[v + 1] = V::load_first(xp + ih * in_w + v * W, last_in);
          } else {
            xv[v + 1] = V::zero();
          }
        }
        xv[NV + 1] = V::zero();
        int64_t kh[RB];
        bool use[RB];
        for (int r = 0; r < RB; ++r) {
          kh[r] = ih - (oh0 + r) + g.pad_h;
          use[r] = r < rows && kh[r] >= 0 && kh[r] < K;
        }
        // One tap column at a time (K x NV shifted vectors would not fit the registers).
        for (int kw = 0; kw < K; ++kw) {
          const bool right = kw >= g.pad_w;
          R xs[NV];
          for (int v = 0; v < NV; ++v)
            xs[v] = kw == g.pad_w ? xv[v + 1]
                    : right       ? V::permute_pair(xv[v + 1], index[kw], xv[v + 2])
                                  : V::permute_pair(xv[v], index[kw], xv[v + 1]);
          for (int r = 0; r < RB; ++r) {
            if (!use[r]) continue;
            const R wv = V::set1(wp[kh[r] * K + kw]);
            for (int v = 0; v < NV; ++v) acc[r][v] = V::fmadd(wv, xs[v], acc[r][v]);
          }
        }
      }
      for (int r = 0; r < rows; ++r) {
        float* out = yp + (oh0 + r) * wo;
        for (int v = 0; v < NV; ++v) {
          const int64_t left = wo - v * W;
          if (left <= 0) break;
          const R res = conv_activation_detail::apply<V>(act, acc[r][v]);
          if (left >= W) {
            V::storeu(out + v * W, res);
          } else {
            V::store_first(out + v * W, res, left);
          }
        }
      }
    }
  }
}

template <class V, int K>
auto narrow_planes_fn(int64_t nv) {
  return nv == 1   ? forward_narrow_row_planes<V, K>
         : nv == 2 ? forward_narrow_planes<V, K, 2>
         : nv == 3 ? forward_narrow_planes<V, K, 3>
                   : forward_narrow_planes<V, K, 4>;
}

// nv: vectors per row at stride 1 (narrow_vectors), 0 for the stride-2 kernel (narrow_stride2_fits).
template <class V>
void forward_narrow(const ConvGeometry& g, int64_t nv, const float* x, const float* w, const float* bias, float* y,
                    ConvActivation act, bool parallel) {
  void (*planes_fn)(const ConvGeometry&, const float*, const float*, const float*, float*, ConvActivation, int64_t,
                    int64_t) = nv == 0 ? (g.kernel_h == 3   ? forward_narrow_row_planes<V, 3, 2>
                                          : g.kernel_h == 5 ? forward_narrow_row_planes<V, 5, 2>
                                                            : forward_narrow_row_planes<V, 7, 2>)
                               : g.kernel_h == 3 ? narrow_planes_fn<V, 3>(nv)
                               : g.kernel_h == 5 ? narrow_planes_fn<V, 5>(nv)
                                                 : narrow_planes_fn<V, 7>(nv);
  const int64_t planes = g.batch * g.in_channels;
  if (!parallel) {
    planes_fn(g, x, w, bias, y, act, 0, planes);
    return;
  }
#pragma omp parallel
  {
    // Contiguous, equal ranges of planes: the threads' halves of the activations stay apart.
    const int64_t t = omp_get_thread_num(), nt = omp_get_num_threads();
    planes_fn(g, x, w, bias, y, act, planes * t / nt, planes * (t + 1) / nt);
  }
}

// Below this many multiply-adds a depthwise forward stays on one thread: waking the second costs about what
// ~2^18 of these memory-bound MACs take (MobileNetV3-L's late 4x16 and 8x32 layers).
constexpr int64_t kParallelMinMacs = int64_t(1) << 18;

template <class V>
void forward(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y,
             ConvActivation act) {
  const int64_t planes = g.batch * g.in_channels, c_n = g.in_channels;
  const int64_t in_plane = g.in_h * g.in_w, out_plane = g.out_h() * g.out_w(), taps = g.kernel_area();
  // One thread: no region at all (a one-thread region costs ~1 us, docs/threading.md).
  const bool parallel = !omp_in_parallel() && omp_get_max_threads() > 1 && planes >= 2 &&
                        planes * out_plane * taps >= kParallelMinMacs;
  if constexpr (HasNarrowRows<V>) {
    if (const int64_t nv = narrow_vectors<V>(g); nv > 0) {
      forward_narrow<V>(g, nv, x, w, bias, y, act, parallel);
      return;
    }
    if (narrow_stride2_fits<V>(g)) {
      forward_narrow<V>(g, 0, x, w, bias, y, act, parallel);
      return;
    }
  }
  const PaddedLayout l = padded_layout<V>(g);
  const TapOffsets<V> taps_of(g, l);
  const int64_t* tap_off = taps_of.off;
  // The common square kernels at stride_h 1 with the kernel size known to the compiler (row_block).
  void (*plane_fn)(const ConvGeometry&, const PaddedLayout&, const int64_t*, const float*, const float*, float,
                   ConvActivation, float*) = forward_plane<V>;
  if (g.stride_h == 1 && g.dilation_h == 1 && g.kernel_h == g.kernel_w) {
    if (g.kernel_h == 3) plane_fn = forward_plane<V, 3, 3>;
    if (g.kernel_h == 5) plane_fn = forward_plane<V, 5, 5>;
    if (g.kernel_h == 7) plane_fn = forward_plane<V, 7, 7>;
  }
  auto run = [&](int64_t p, float* scratch) {
    const int64_t c = p % c_n;
    fill_padded<V>(g, l, x + p * in_plane, scratch);
    plane_fn(g, l, tap_off, scratch, w + c * taps, bias ? bias[c] : 0.0f, act, y + p * out_plane);
  };
  // Small layers run here without entering an OpenMP region at all (even a one-thread region costs about a
  // microsecond, a tenth of MobileNetV3-L's 4x16 depthwise layers).
  if (!parallel) {
    Buffer<V> scratch(l.size());
    for (int64_t p = 0; p < planes; ++p) run(p, scratch.data);
    return;
  }
  const int threads = omp_get_max_threads();
  BalancedRange range(planes, threads);
#pragma omp parallel num_threads(threads)
  {
    Buffer<V> scratch(l.size());
    range.run(omp_get_thread_num(), [&](int64_t p) { run(p, scratch.data); });
  }
}

}  // namespace omniloc::kernels::depthwise_detail
