#include "layers/dropout.h"

#include <stdexcept>
#include <string>

#include "engine/ops.h"
#include "layers/layer_trace.h"

namespace omniloc {

Dropout::Dropout(float p, Rng& rng) : p_(0.0f), rng_(&rng) { set_p(p); }

void Dropout::set_p(float p) {
  if (!(p >= 0.0f && p < 1.0f)) throw std::invalid_argument("Dropout: p must be in [0, 1), got " + std::to_string(p));
  p_ = p;
}

Tensor Dropout::forward(const Tensor& x) {
  Tensor y = (!is_training() || p_ == 0.0f) ? x : ops::dropout(x, p_, true, *rng_);
  layer_trace::record_layer(*this, "Dropout", x, y);
  return y;
}

}  // namespace omniloc
