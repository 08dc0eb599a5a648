// Regularisation that is the identity at inference: dropout and stochastic depth.
//   dropout           training: mask_i ~ Bernoulli(1 - p), y = x * mask / (1 - p)   (p = 1: y = 0)
//   stochastic_depth  torchvision.ops.stochastic_depth(mode="row"): one Bernoulli(1 - p) per sample (dim 0),
//                     survivors divided by 1 - p (p = 1: y = 0)
//   backward          gx = gy * the same multiplier (recorded by ops::mul with the multiplier as a constant)
// The masks are drawn from `rng` in element order, so a seed gives the same mask on every thread count.
#include <stdexcept>
#include <string>

#include "engine/ops.h"
#include "engine/random.h"

namespace omniloc::ops {

namespace {
void check_probability(float p, const char* op) {
  if (!(p >= 0.0f && p <= 1.0f))
    throw std::invalid_argument(std::string(op) + ": probability must be in [0, 1], got " + std::to_string(p));
}
}  // namespace

Tensor dropout(const Tensor& x, float p, bool training, Rng& rng) {
  check_probability(p, "dropout");
  if (!training || p == 0.0f) return x.contiguous();
  Tensor multiplier = Tensor::empty(x.shape());
  float* m = multiplier.data();
  const float keep_scale = p == 1.0f ? 0.0f : 1.0f / (1.0f - p);
  const double keep = 1.0 - static_cast<double>(p);
  for (int64_t i = 0, n = multiplier.numel(); i < n; ++i) m[i] = rng.bernoulli(keep) ? keep_scale : 0.0f;
  return mul(x, multiplier);
}

Tensor stochastic_depth(const Tensor& x, float p, bool training, Rng& rng) {
  check_probability(p, "stochastic_depth");
  if (!training || p == 0.0f) return x.contiguous();
  if (x.dim() < 1) throw std::invalid_argument("stochastic_depth: needs a batch dimension, got a scalar");
  Shape noise_shape(static_cast<size_t>(x.dim()), 1);
  noise_shape[0] = x.size(0);
  Tensor noise = Tensor::empty(noise_shape);
  const double survival = 1.0 - static_cast<double>(p);
  const float survivor_scale = p == 1.0f ? 0.0f : static_cast<float>(1.0 / survival);
  for (int64_t n = 0; n < x.size(0); ++n) noise.data()[n] = rng.bernoulli(survival) ? survivor_scale : 0.0f;
  return mul(x, noise);
}

}  // namespace omniloc::ops
