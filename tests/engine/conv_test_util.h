// What the convolution tests share: the layer's sizes, small-integer operands, the reference's three passes, and
// for kernels whose transforms round the plain reference in double with the residual and ReLU applied and each
// output's sum of |terms|, against which the error is bounded (a wrong tap or tile misses by whole terms;
// rounding stays a small fraction of that sum).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_reference.h"
#include "engine/random.h"

namespace omniloc::test {

inline int64_t input_size(const kernels::ConvGeometry& g) { return g.batch * g.in_channels * g.in_h * g.in_w; }
inline int64_t weight_size(const kernels::ConvGeometry& g) {
  return g.out_channels * g.in_per_group() * g.kernel_area();
}
inline int64_t output_size(const kernels::ConvGeometry& g) {
  return g.batch * g.out_channels * g.out_h() * g.out_w();
}

// n values in -3..3: every product and sum of a test layer exact in float.
inline std::vector<float> small_ints(int64_t n, Rng& rng) {
  std::vector<float> v(static_cast<size_t>(n));
  for (auto& x : v) x = static_cast<float>(rng.uniform_int(7) - 3);
  return v;
}

// The reference's three passes in float, exact on small integers: y = conv(x, w) + b (no bias when b is empty)
// and the gradients of x and w for grad_y.
struct ReferencePasses {
  std::vector<float> y, grad_x, grad_w;
};
inline ReferencePasses reference_passes(const kernels::ConvGeometry& g, const std::vector<float>& x,
                                        const std::vector<float>& w, const std::vector<float>& b,
                                        const std::vector<float>& grad_y) {
  ReferencePasses r{std::vector<float>(static_cast<size_t>(output_size(g))),
                    std::vector<float>(static_cast<size_t>(input_size(g))),
                    std::vector<float>(static_cast<size_t>(weight_size(g)))};
  kernels::conv2d_forward_reference<float>(g, x.data(), w.data(), b.empty() ? nullptr : b.data(), r.y.data());
  kernels::conv2d_backward_input_reference<float>(g, grad_y.data(), w.data(), r.grad_x.data());
  kernels::conv2d_backward_weight_reference<float>(g, x.data(), grad_y.data(), r.grad_w.data());
  return r;
}

struct ConvReferenceBound {
  std::vector<double> y;          // max(0, conv(x, w) + b + residual)
  std::vector<double> magnitude;  // conv(|x|, |w|) + |b| + |residual|
};

inline ConvReferenceBound conv_reference_relu_residual(const kernels::ConvGeometry& g, const std::vector<float>& x,
                                                       const std::vector<float>& w, const std::vector<float>& b,
                                                       const std::vector<float>& residual) {
  const size_t ny = residual.size();
  std::vector<double> xd(x.begin(), x.end()), wd(w.begin(), w.end()), bd(b.begin(), b.end());
  ConvReferenceBound r{std::vector<double>(ny), std::vector<double>(ny)};
  kernels::conv2d_forward_reference<double>(g, xd.data(), wd.data(), bd.data(), r.y.data());
  for (auto* v : {&xd, &wd, &bd})
    for (double& e : *v) e = std::abs(e);
  kernels::conv2d_forward_reference<double>(g, xd.data(), wd.data(), bd.data(), r.magnitude.data());
  for (size_t i = 0; i < ny; ++i) {
    r.y[i] = std::max(0.0, r.y[i] + residual[i]);
    r.magnitude[i] += std::abs(residual[i]);
  }
  return r;
}

// A layer of small integers, drawn in this order: x, w, b, a residual; and its reference with the bound.
struct SmallIntLayer {
  std::vector<float> x, w, b, residual;
  ConvReferenceBound reference;
};
inline SmallIntLayer small_int_layer(const kernels::ConvGeometry& g, Rng& rng) {
  SmallIntLayer l;
  l.x = small_ints(input_size(g), rng);
  l.w = small_ints(weight_size(g), rng);
  l.b = small_ints(g.out_channels, rng);
  l.residual = small_ints(output_size(g), rng);
  l.reference = conv_reference_relu_residual(g, l.x, l.w, l.b, l.residual);
  return l;
}

}  // namespace omniloc::test
