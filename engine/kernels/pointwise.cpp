// Dispatch and threading for the element-wise kernels: each big array is cut into cache-sized chunks spread over
// OpenMP threads; each chunk runs the active ISA's whole-vector body, then the scalar reference on its tail.
#include "engine/kernels/pointwise.h"

#include <algorithm>
#include <cmath>

#include "engine/kernels/cpu_features.h"
#include "engine/threading.h"

namespace omniloc::kernels {

const char* unary_name(Unary op) {
  switch (op) {
    case Unary::Relu: return "relu";
    case Unary::Relu6: return "relu6";
    case Unary::Hardswish: return "hardswish";
    case Unary::Hardsigmoid: return "hardsigmoid";
    case Unary::Silu: return "silu";
    case Unary::Sigmoid: return "sigmoid";
    case Unary::Gelu: return "gelu";
  }
  return "?";
}

namespace {

// Below this many elements a parallel region costs more than it saves (memory-bound loops run ~1-4 GB/s per
// core at this size, and an OpenMP fork/join is a few microseconds).
constexpr int64_t kParallelMin = int64_t(1) << 15;
constexpr int64_t kChunk = int64_t(1) << 14;  // 64 KiB of floats per chunk: a multiple of every vector width

// Runs body(begin, end) over [0, n) in chunks, in parallel when n is big.
template <class Body>
void for_chunks(int64_t n, Body&& body) {
  if (n < kParallelMin || num_threads() <= 1) {
    body(int64_t(0), n);
    return;
  }
  const int64_t chunks = (n + kChunk - 1) / kChunk;
#pragma omp parallel for schedule(static) num_threads(num_threads())
  for (int64_t c = 0; c < chunks; ++c) body(c * kChunk, std::min(n, (c + 1) * kChunk));
}

}  // namespace

void unary_forward(Unary op, const float* x, float* y, int64_t n) {
  const Isa isa = active_isa();
  for_chunks(n, [&](int64_t b, int64_t e) {
    int64_t done = 0;
    if (isa == Isa::Avx512) done = avx512::unary_forward(op, x + b, y + b, e - b);
    else if (isa == Isa::Avx2) done = avx2::unary_forward(op, x + b, y + b, e - b);
    unary_forward_reference(op, x + b + done, y + b + done, e - b - done);
  });
}

void unary_backward(Unary op, const float* x, const float* gy, float* gx, int64_t n) {
  const Isa isa = active_isa();
  for_chunks(n, [&](int64_t b, int64_t e) {
    int64_t done = 0;
    if (isa == Isa::Avx512) done = avx512::unary_backward(op, x + b, gy + b, gx + b, e - b);
    else if (isa == Isa::Avx2) done = avx2::unary_backward(op, x + b, gy + b, gx + b, e - b);
    unary_backward_reference(op, x + b + done, gy + b + done, gx + b + done, e - b - done);
  });
}

void add_same_shape(const float* a, const float* b, float* y, int64_t n) {
  const Isa isa = active_isa();
  for_chunks(n, [&](int64_t s, int64_t e) {
    int64_t done = 0;
    if (isa == Isa::Avx512) done = avx512::add(a + s, b + s, y + s, e - s);
    else if (isa == Isa::Avx2) done = avx2::add(a + s, b + s, y + s, e - s);
    for (int64_t i = s + done; i < e; ++i) y[i] = a[i] + b[i];
  });
}

void mul_same_shape(const float* a, const float* b, float* y, int64_t n) {
  const Isa isa = active_isa();
  for_chunks(n, [&](int64_t s, int64_t e) {
    int64_t done = 0;
    if (isa == Isa::Avx512) done = avx512::mul(a + s, b + s, y + s, e - s);
    else if (isa == Isa::Avx2) done = avx2::mul(a + s, b + s, y + s, e - s);
    for (int64_t i = s + done; i < e; ++i) y[i] = a[i] * b[i];
  });
}

namespace {
// channel_affine's rows, and with a residual channel_affine_add_relu's: each row's whole vectors on the active
// ISA, its tail by the scalar expression (the split batch_norm_row_* repeat to recompute the ReLU's mask).
void channel_affine_rows(const ChannelAffineShape& s, const float* x, const float* scale, const float* shift,
                         const float* residual, float* y) {
  const Isa isa = active_isa();
  const int64_t rows = s.outer * s.channels;
  auto row = [&](int64_t r) {
    const int64_t k = s.per_outer ? r : r % s.channels;
    const float a = scale ? scale[k] : 1.0f;
    const float b = shift ? shift[k] : 0.0f;
    const float* xr = x + r * s.inner;
    float* yr = y + r * s.inner;
    int64_t done = 0;
    if (residual) {
      const float* rr = residual + r * s.inner;
      if (isa == Isa::Avx512) done = avx512::affine_add_relu(xr, a, b, rr, yr, s.inner);
      else if (isa == Isa::Avx2) done = avx2::affine_add_relu(xr, a, b, rr, yr, s.inner);
      for (int64_t i = done; i < s.inner; ++i) yr[i] = unary_reference(Unary::Relu, (xr[i] * a + b) + rr[i]);
    } else if (s.relu) {
      if (isa == Isa::Avx512) done = avx512::affine_relu(xr, a, b, yr, s.inner);
      else if (isa == Isa::Avx2) done = avx2::affine_relu(xr, a, b, yr, s.inner);
      for (int64_t i = done; i < s.inner; ++i) yr[i] = unary_reference(Unary::Relu, xr[i] * a + b);
    } else {
      if (isa == Isa::Avx512) done = avx512::affine(xr, a, b, yr, s.inner);
      else if (isa == Isa::Avx2) done = avx2::affine(xr, a, b, yr, s.inner);
      for (int64_t i = done; i < s.inner; ++i) yr[i] = xr[i] * a + b;
    }
  };
  if (rows * s.inner < kParallelMin || num_threads() <= 1) {
    for (int64_t r = 0; r < rows; ++r) row(r);
    return;
  }
#pragma omp parallel for schedule(static) num_threads(num_threads())
  for (int64_t r = 0; r < rows; ++r) row(r);
}

// The mask of a row's tail from element `done` on.
BatchNormRowMask shifted(BatchNormRowMask m, int64_t done) {
  if (m.residual) m.residual += done;
  if (m.masked) m.masked += done;
  return m;
}
}  // namespace

void channel_affine(const ChannelAffineShape& s, const float* x, const float* scale, const float* shift, float* y) {
  channel_affine_rows(s, x, scale, shift, nullptr, y);
}

void channel_affine_add_relu(const ChannelAffineShape& s, const float* x, const float* scale, const float* shift,
                             const float* residual, float* y) {
  channel_affine_rows(s, x, scale, shift, residual, y);
}

// The vector prefix on the active ISA, the tail by the reference: the same split as channel_affine's rows, so the
// ReLU mask is recomputed by the arithmetic that made each element.
void batch_norm_row_sums(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                         double* sum_gy, double* sum_gy_xc) {
  const Isa isa = active_isa();
  int64_t done = 0;
  double g = 0.0, gx = 0.0;
  if (isa == Isa::Avx512) done = avx512::batch_norm_row_sums(x, gy, n, mf, mask, &g, &gx);
  else if (isa == Isa::Avx2) done = avx2::batch_norm_row_sums(x, gy, n, mf, mask, &g, &gx);
  double tail_g = 0.0, tail_x = 0.0;
  batch_norm_row_sums_reference(x + done, gy + done, n - done, mf, shifted(mask, done), &tail_g, &tail_x);
  *sum_gy = g + tail_g;
  *sum_gy_xc = gx + tail_x;
}

void batch_norm_row_apply(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                          float kf, float bf, float cf, float* gx) {
  const Isa isa = active_isa();
  int64_t done = 0;
  if (isa == Isa::Avx512) done = avx512::batch_norm_row_apply(x, gy, n, mf, mask, kf, bf, cf, gx);
  else if (isa == Isa::Avx2) done = avx2::batch_norm_row_apply(x, gy, n, mf, mask, kf, bf, cf, gx);
  batch_norm_row_apply_reference(x + done, gy + done, n - done, mf, shifted(mask, done), kf, bf, cf, gx + done);
}

namespace {

// The scalar twin of simd::layer_norm_positions (pointwise_simd.h), one position at a time: the same corrected
// two-pass float math, for the scalar ISA and rows shorter than one vector.
void layer_norm_positions_scalar(const NormShape& s, const float* x, const float* w, const float* b, float eps,
                                 int64_t o, int64_t i0, int64_t i1, float* y, float* mean_out, float* invstd_out) {
  const float count = static_cast<float>(s.channels);
  const float* xo = x + o * s.channels * s.inner;
  float* yo = y + o * s.channels * s.inner;
  for (int64_t i = i0; i < i1; ++i) {
    float sum = 0.0f;
    for (int64_t c = 0; c < s.channels; ++c) sum += xo[c * s.inner + i];
    float mean = sum / count, s1 = 0.0f, s2 = 0.0f;
    for (int64_t c = 0; c < s.channels; ++c) {
      const float d = xo[c * s.inner + i] - mean;
      s1 += d;
      s2 += d * d;
    }
    const float delta = s1 / count;
    mean += delta;
    const float var = std::max(s2 / count - delta * delta, 0.0f);
    const float invstd = 1.0f / std::sqrt(var + eps);
    for (int64_t c = 0; c < s.channels; ++c)
      yo[c * s.inner + i] = (xo[c * s.inner + i] - mean) * (invstd * (w ? w[c] : 1.0f)) + (b ? b[c] : 0.0f);
    mean_out[o * s.inner + i] = mean;
    invstd_out[o * s.inner + i] = invstd;
  }
}

}  // namespace

void layer_norm_tile_forward_float(const NormShape& s, const float* x, const float* w, const float* b, float eps,
                                   int64_t o, int64_t i0, int64_t i1, float* y, float* mean, float* invstd) {
  const Isa isa = active_isa();
  const int64_t row = o * s.channels * s.inner + i0, at = o * s.inner + i0;
  int64_t done = 0;
  if (isa == Isa::Avx512)
    done = avx512::layer_norm_row(s.channels, s.inner, x + row, w, b, eps, i1 - i0, y + row, mean + at, invstd + at);
  else if (isa == Isa::Avx2)
    done = avx2::layer_norm_row(s.channels, s.inner, x + row, w, b, eps, i1 - i0, y + row, mean + at, invstd + at);
  if (i0 + done < i1) layer_norm_positions_scalar(s, x, w, b, eps, o, i0 + done, i1, y, mean, invstd);
}

}  // namespace omniloc::kernels
