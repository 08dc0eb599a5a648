#include "layers/stochastic_depth.h"

#include <stdexcept>
#include <string>

#include "engine/ops.h"
#include "layers/layer_trace.h"

namespace omniloc {

StochasticDepth::StochasticDepth(float p, Rng& rng) : p_(p), rng_(&rng) {
  if (!(p >= 0.0f && p < 1.0f))
    throw std::invalid_argument("StochasticDepth: p must be in [0, 1), got " + std::to_string(p));
}

Tensor StochasticDepth::forward(const Tensor& x) {
  Tensor y = (!is_training() || p_ == 0.0f) ? x : ops::stochastic_depth(x, p_, true, *rng_);
  layer_trace::record_layer(*this, "StochasticDepth", x, y);
  return y;
}

}  // namespace omniloc
