// Element-wise kernels: the activations (forward and derivative), same-shape add/mul, and the per-channel
// affine map y = x * scale[c] + shift[c] that BatchNorm inference, squeeze-excitation and layer scale reduce to.
//
// Each kernel has a plain scalar reference templated on T (so the gradient checks run it in double) and a
// dispatched float entry point that picks the AVX-512 / AVX2 path from kernels::active_isa() and threads big
// arrays with OpenMP. The SIMD files (pointwise_avx2.cpp, pointwise_avx512.cpp) handle whole vectors only;
// the leftover tail always runs through the scalar reference here, so every path shares one definition of
// the math at the edges.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "engine/kernels/norm_reference.h"

namespace omniloc::kernels {

enum class Unary { Relu, Relu6, Hardswish, Hardsigmoid, Silu, Sigmoid, Gelu };
const char* unary_name(Unary op);

// ---- scalar reference: y = f(x) and f'(x) ---------------------------------------------------------------
// Gradients follow PyTorch's conventions at the kinks:
//   relu'(0) = 0;  relu6'(x) = 1 on the open interval (0, 6);
//   hardswish'(x) = 0 for x < -3, x/3 + 0.5 for -3 <= x < 3, 1 for x >= 3  (what PyTorch 1.13's
//   hardswish_backward returns: -0.5 at x = -3 and 1 at x = 3, checked in test_ops_torch.cpp);
//   hardsigmoid'(x) = 1/6 on the open interval (-3, 3), 0 outside.
template <class T>
T unary_reference(Unary op, T x) {
  switch (op) {
    case Unary::Relu: return x > T(0) ? x : T(0);
    case Unary::Relu6: return x > T(0) ? (x < T(6) ? x : T(6)) : T(0);
    case Unary::Hardswish: {
      const T r = x + T(3) > T(0) ? (x + T(3) < T(6) ? x + T(3) : T(6)) : T(0);
      return x * r / T(6);
    }
    case Unary::Hardsigmoid: {
      const T r = x + T(3) > T(0) ? (x + T(3) < T(6) ? x + T(3) : T(6)) : T(0);
      return r / T(6);
    }
    case Unary::Sigmoid: return T(1) / (T(1) + std::exp(-x));
    case Unary::Silu: return x / (T(1) + std::exp(-x));
    case Unary::Gelu: return x * T(0.5) * (T(1) + std::erf(x * T(0.70710678118654752440)));
  }
  return x;
}

template <class T>
T unary_derivative_reference(Unary op, T x) {
  switch (op) {
    case Unary::Relu: return x > T(0) ? T(1) : T(0);
    case Unary::Relu6: return (x > T(0) && x < T(6)) ? T(1) : T(0);
    case Unary::Hardswish:
      if (x < T(-3)) return T(0);
      if (x < T(3)) return x / T(3) + T(0.5);
      return T(1);
    case Unary::Hardsigmoid: return (x > T(-3) && x < T(3)) ? T(1) / T(6) : T(0);
    case Unary::Sigmoid: {
      const T s = T(1) / (T(1) + std::exp(-x));
      return s * (T(1) - s);
    }
    case Unary::Silu: {
      const T s = T(1) / (T(1) + std::exp(-x));
      return s * (T(1) + x * (T(1) - s));
    }
    case Unary::Gelu: {
      // d/dx [x Phi(x)] = Phi(x) + x phi(x)
      const T cdf = T(0.5) * (T(1) + std::erf(x * T(0.70710678118654752440)));
      const T pdf = std::exp(T(-0.5) * x * x) * T(0.39894228040143267794);
      return cdf + x * pdf;
    }
  }
  return T(1);
}

// The loops take the op as a template argument so the switch above folds away (one branch-free loop per op,
// which the compiler can vectorise at its baseline ISA) instead of running once per element.
template <Unary Op, class T>
void unary_forward_loop(const T* x, T* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = unary_reference(Op, x[i]);
}

template <Unary Op, class T>
void unary_backward_loop(const T* x, const T* gy, T* gx, int64_t n) {
  for (int64_t i = 0; i < n; ++i) gx[i] = gy[i] * unary_derivative_reference(Op, x[i]);
}

template <class T>
void unary_forward_reference(Unary op, const T* x, T* y, int64_t n) {
  switch (op) {
    case Unary::Relu: return unary_forward_loop<Unary::Relu>(x, y, n);
    case Unary::Relu6: return unary_forward_loop<Unary::Relu6>(x, y, n);
    case Unary::Hardswish: return unary_forward_loop<Unary::Hardswish>(x, y, n);
    case Unary::Hardsigmoid: return unary_forward_loop<Unary::Hardsigmoid>(x, y, n);
    case Unary::Silu: return unary_forward_loop<Unary::Silu>(x, y, n);
    case Unary::Sigmoid: return unary_forward_loop<Unary::Sigmoid>(x, y, n);
    case Unary::Gelu: return unary_forward_loop<Unary::Gelu>(x, y, n);
  }
}

// gx = gy * f'(x)
template <class T>
void unary_backward_reference(Unary op, const T* x, const T* gy, T* gx, int64_t n) {
  switch (op) {
    case Unary::Relu: return unary_backward_loop<Unary::Relu>(x, gy, gx, n);
    case Unary::Relu6: return unary_backward_loop<Unary::Relu6>(x, gy, gx, n);
    case Unary::Hardswish: return unary_backward_loop<Unary::Hardswish>(x, gy, gx, n);
    case Unary::Hardsigmoid: return unary_backward_loop<Unary::Hardsigmoid>(x, gy, gx, n);
    case Unary::Silu: return unary_backward_loop<Unary::Silu>(x, gy, gx, n);
    case Unary::Sigmoid: return unary_backward_loop<Unary::Sigmoid>(x, gy, gx, n);
    case Unary::Gelu: return unary_backward_loop<Unary::Gelu>(x, gy, gx, n);
  }
}

// y[o, c, i] = x[o, c, i] * scale[c] + shift[c] for o < outer, c < channels, i < inner.
// scale or shift may be null (1 and 0). With outer_broadcast, scale and shift are [outer, channels]
// (one row per sample, as squeeze-excitation's [N, C, 1, 1] gate) instead of [channels].
// With relu, y = relu(x * scale[c] + shift[c]): a training BatchNorm and the ReLU after it in one pass.
struct ChannelAffineShape {
  int64_t outer = 1, channels = 1, inner = 1;
  bool per_outer = false;  // scale/shift indexed by (o, c) instead of c
  bool relu = false;
};

template <class T>
void channel_affine_reference(const ChannelAffineShape& s, const T* x, const T* scale, const T* shift, T* y) {
  for (int64_t o = 0; o < s.outer; ++o) {
    for (int64_t c = 0; c < s.channels; ++c) {
      const int64_t k = s.per_outer ? o * s.channels + c : c;
      const T a = scale ? scale[k] : T(1);
      const T b = shift ? shift[k] : T(0);
      const int64_t base = (o * s.channels + c) * s.inner;
      for (int64_t i = 0; i < s.inner; ++i) {
        const T v = x[base + i] * a + b;
        y[base + i] = s.relu ? unary_reference(Unary::Relu, v) : v;
      }
    }
  }
}

// The two per-row passes of a training BatchNorm's backward (ops::batch_norm), on one row of n elements (one
// image's plane of one channel), optionally through the ReLU that followed it: with mask.relu, gy counts only
// where the forward's y = x * a + b, recomputed with channel_affine's own arithmetic (so on the same elements),
// is > 0.
//   sums:   *sum_gy = sum gy,  *sum_gy_xc = sum gy (x - mf)   (float within blocks of kBatchNormSumBlock, double
//           across them: the rounding error of a 256-term float sum, not of an n-term one)
//   apply:  gx = kf gy + bf (x - mf) + cf
// The scalar loops (batch_norm_row_*_reference, float arithmetic as written) are the oracle; the dispatched ones
// run whole vectors on the active ISA (FMAs) and the tail through the reference. Not threaded (the op splits
// channels).
struct BatchNormRowMask {
  bool relu = false;
  float a = 1.0f, b = 0.0f;  // the forward's scale and shift of this row's channel
  // relu(x a + b + residual) instead (a ResNet block's end, channel_affine_add_relu): this row of the residual,
  // and where the sums pass stores the masked gy (the residual's gradient, and apply's gy after it).
  const float* residual = nullptr;
  float* masked = nullptr;
};
constexpr int64_t kBatchNormSumBlock = 256;

inline bool batch_norm_row_passes(const BatchNormRowMask& m, const float* x, int64_t i) {
  if (!m.relu) return true;
  return m.residual ? (x[i] * m.a + m.b) + m.residual[i] > 0.0f : x[i] * m.a + m.b > 0.0f;
}

inline void batch_norm_row_sums_reference(const float* x, const float* gy, int64_t n, float mf,
                                          const BatchNormRowMask& mask, double* sum_gy, double* sum_gy_xc) {
  double total_g = 0.0, total_x = 0.0;
  for (int64_t i0 = 0; i0 < n; i0 += kBatchNormSumBlock) {
    float block_g = 0.0f, block_x = 0.0f;
    for (int64_t i = i0; i < std::min(n, i0 + kBatchNormSumBlock); ++i) {
      const float g = batch_norm_row_passes(mask, x, i) ? gy[i] : 0.0f;
      if (mask.masked) mask.masked[i] = g;
      block_g += g;
      block_x += g * (x[i] - mf);
    }
    total_g += block_g;
    total_x += block_x;
  }
  *sum_gy = total_g;
  *sum_gy_xc = total_x;
}

inline void batch_norm_row_apply_reference(const float* x, const float* gy, int64_t n, float mf,
                                           const BatchNormRowMask& mask, float kf, float bf, float cf, float* gx) {
  for (int64_t i = 0; i < n; ++i) {
    const float g = batch_norm_row_passes(mask, x, i) ? gy[i] : 0.0f;
    gx[i] = kf * g + bf * (x[i] - mf) + cf;
  }
}

// ---- dispatched float kernels (scalar / AVX2 / AVX-512 by active_isa(), OpenMP for big arrays) ----------

void unary_forward(Unary op, const float* x, float* y, int64_t n);
void unary_backward(Unary op, const float* x, const float* gy, float* gx, int64_t n);
void add_same_shape(const float* a, const float* b, float* y, int64_t n);
void mul_same_shape(const float* a, const float* b, float* y, int64_t n);
void channel_affine(const ChannelAffineShape& s, const float* x, const float* scale, const float* shift, float* y);
// y = relu((x * scale[c] + shift[c]) + residual), the affine part as channel_affine computes it (s.relu ignored):
// a training BatchNorm, the residual sum and the ReLU of a ResNet block's end in one pass.
void channel_affine_add_relu(const ChannelAffineShape& s, const float* x, const float* scale, const float* shift,
                             const float* residual, float* y);
void batch_norm_row_sums(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                         double* sum_gy, double* sum_gy_xc);
void batch_norm_row_apply(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                          float kf, float bf, float cf, float* gx);

// LayerNorm over C at positions [i0, i1) of row o of [outer, C, inner] (ConvNeXt's LayerNorm2d on NCHW): the
// outputs of layer_norm_tile_forward (y, and mean and invstd per position), computed in float by the corrected
// two-pass algorithm (pointwise_simd.h), vectorised across positions (the pixels of one channel are
// contiguous). Ranges shorter than one vector and the scalar ISA run the same math one position at a time.
// Against the double reference: mean and invstd within ~1e-6 relative, y within ~2e-6 of its scale at C = 1536
// (tests/engine/test_ops_misc.cpp). Not threaded (the caller splits positions into tiles).
void layer_norm_tile_forward_float(const NormShape& s, const float* x, const float* w, const float* b, float eps,
                                   int64_t o, int64_t i0, int64_t i1, float* y, float* mean, float* invstd);

// ---- the per-ISA whole-vector bodies (defined in pointwise_avx2.cpp / pointwise_avx512.cpp) -------------
// Each processes a prefix of the array that is a multiple of its vector width and returns its length; the
// caller finishes the tail with the reference. Only called when the CPU supports the ISA.
namespace avx2 {
int64_t layer_norm_row(int64_t channels, int64_t inner, const float* x, const float* w, const float* b, float eps,
                       int64_t n, float* y, float* mean, float* invstd);
int64_t unary_forward(Unary op, const float* x, float* y, int64_t n);
int64_t unary_backward(Unary op, const float* x, const float* gy, float* gx, int64_t n);
int64_t add(const float* a, const float* b, float* y, int64_t n);
int64_t mul(const float* a, const float* b, float* y, int64_t n);
int64_t affine(const float* x, float a, float b, float* y, int64_t n);  // y = x * a + b
int64_t affine_relu(const float* x, float a, float b, float* y, int64_t n);  // y = relu(x * a + b)
int64_t affine_add_relu(const float* x, float a, float b, const float* r, float* y, int64_t n);  // relu(x a + b + r)
// The whole-vector prefixes of batch_norm_row_sums (its length, and the sums of that prefix) and of
// batch_norm_row_apply.
int64_t batch_norm_row_sums(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                            double* sum_gy, double* sum_gy_xc);
int64_t batch_norm_row_apply(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                             float kf, float bf, float cf, float* gx);
}  // namespace avx2
namespace avx512 {
int64_t layer_norm_row(int64_t channels, int64_t inner, const float* x, const float* w, const float* b, float eps,
                       int64_t n, float* y, float* mean, float* invstd);
int64_t unary_forward(Unary op, const float* x, float* y, int64_t n);
int64_t unary_backward(Unary op, const float* x, const float* gy, float* gx, int64_t n);
int64_t add(const float* a, const float* b, float* y, int64_t n);
int64_t mul(const float* a, const float* b, float* y, int64_t n);
int64_t affine(const float* x, float a, float b, float* y, int64_t n);
int64_t affine_relu(const float* x, float a, float b, float* y, int64_t n);  // y = relu(x * a + b)
int64_t affine_add_relu(const float* x, float a, float b, const float* r, float* y, int64_t n);  // relu(x a + b + r)
// The whole-vector prefixes of batch_norm_row_sums (its length, and the sums of that prefix) and of
// batch_norm_row_apply.
int64_t batch_norm_row_sums(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                            double* sum_gy, double* sum_gy_xc);
int64_t batch_norm_row_apply(const float* x, const float* gy, int64_t n, float mf, const BatchNormRowMask& mask,
                             float kf, float bf, float cf, float* gx);
}  // namespace avx512

}  // namespace omniloc::kernels
