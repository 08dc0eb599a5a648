// For the tests of convolution kernels whose transforms round (Winograd, space-to-depth on Winograd): the plain
// reference in double with the residual and ReLU applied, and each output's sum of |terms|, against which the
// error is bounded (a wrong tap or tile misses by whole terms; rounding stays a small fraction of that sum).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_reference.h"

namespace omniloc::test {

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

}  // namespace omniloc::test
