#include "layers/squeeze_excitation.h"

#include "engine/ops.h"
#include "layers/layer_trace.h"

namespace omniloc {

SqueezeExcitation::SqueezeExcitation(const SqueezeExcitationConfig& c)
    : fc1(Conv2dConfig{.in_channels = c.channels, .out_channels = c.squeeze_channels, .bias = true,
                       .vector_input = true}),
      fc2(Conv2dConfig{.in_channels = c.squeeze_channels, .out_channels = c.channels, .bias = true,
                       .vector_input = true}),
      config_(c) {
  register_module("fc1", fc1);
  register_module("fc2", fc2);
}

Tensor SqueezeExcitation::scale(const Tensor& x) {
  Tensor s = ops::adaptive_avg_pool2d(x, 1, 1);
  layer_trace::record_layer(*this, "AdaptiveAvgPool2d", x, s);
  s = apply_activation(config_.activation, fc1.forward(s), *this);
  return apply_activation(config_.gate, fc2.forward(s), *this);
}

Tensor SqueezeExcitation::forward(const Tensor& x) { return ops::mul(x, scale(x)); }

}  // namespace omniloc
