#include "layers/conv_norm_act.h"

#include "engine/ops.h"

namespace omniloc {

namespace {
Conv2dConfig conv_config(const ConvNormActConfig& c) {
  return Conv2dConfig{.in_channels = c.in_channels, .out_channels = c.out_channels, .kernel_h = c.kernel,
                      .kernel_w = c.kernel, .stride = c.stride, .padding = c.padding, .dilation = c.dilation,
                      .groups = c.groups, .bias = !c.norm};
}
}  // namespace

Conv2dNormActivation::Conv2dNormActivation(const ConvNormActConfig& config)
    : config_(config), conv_(conv_config(config)) {
  register_module("0", conv_);
  if (config.norm) {
    bn_ = std::make_unique<BatchNorm2d>(config.out_channels, config.bn);
    register_module("1", *bn_);
  }
}

Tensor Conv2dNormActivation::forward(const Tensor& x) {
  // ReLU, Hardswish and SiLU run in (or right after) the folded convolution's store (ConvBnFold::forward_fused).
  if (bn_ && ConvBnFold::fusable(config_.activation))
    return fold_.forward_fused(x, conv_, *bn_, config_.activation, Tensor(), *this);
  Tensor y = bn_ ? fold_.forward(x, conv_, *bn_) : conv_.forward(x);
  return apply_activation(config_.activation, y, *this);
}

Tensor Conv2dNormActivation::forward_add(const Tensor& x, const Tensor& identity) {
  if (bn_ && ConvBnFold::fusable(config_.activation))
    return fold_.forward_fused(x, conv_, *bn_, config_.activation, identity, *this);
  Tensor y = bn_ ? fold_.forward(x, conv_, *bn_) : conv_.forward(x);
  return apply_activation(config_.activation, ops::add(y, identity), *this);
}

}  // namespace omniloc
