#include "layers/mbconv.h"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "engine/ops.h"
#include "layers/conv_norm_act.h"
#include "layers/squeeze_excitation.h"

namespace omniloc {

int64_t adjust_channels(double v, int64_t divisor) {
  int64_t rounded = std::max<int64_t>(divisor, static_cast<int64_t>(v + divisor / 2.0) / divisor * divisor);
  if (static_cast<double>(rounded) < 0.9 * v) rounded += divisor;
  return rounded;
}

namespace {
void check_config(const MBConvConfig& c, const char* what) {
  if (c.in_channels <= 0 || c.out_channels <= 0 || c.expand_ratio <= 0.0 || c.kernel <= 0 ||
      (c.stride != 1 && c.stride != 2))
    throw std::invalid_argument(std::string(what) + ": bad configuration in=" + std::to_string(c.in_channels) +
                                " out=" + std::to_string(c.out_channels) + " stride=" + std::to_string(c.stride));
}

ConvNormActConfig cna(int64_t in, int64_t out, int kernel, int stride, int groups, Activation act,
                      const BatchNormConfig& bn) {
  return ConvNormActConfig{.in_channels = in, .out_channels = out, .kernel = kernel, .stride = stride,
                           .groups = groups, .norm = true, .bn = bn, .activation = act};
}

Tensor residual(const Tensor& branch, const Tensor& input, StochasticDepth& sd) {
  return ops::add(sd.forward(branch), input);
}
}  // namespace

MBConv::MBConv(const MBConvConfig& c, Rng& rng) : stochastic_depth(c.stochastic_depth_prob, rng), config_(c) {
  check_config(c, "MBConv");
  use_residual_ = c.stride == 1 && c.in_channels == c.out_channels;
  expanded_ = adjust_channels(static_cast<double>(c.in_channels) * c.expand_ratio, 8);
  squeeze_ = std::max<int64_t>(1, c.in_channels / 4);  // from the block input, not the expanded width
  if (expanded_ != c.in_channels)
    block.add<Conv2dNormActivation>(cna(c.in_channels, expanded_, 1, 1, 1, Activation::SiLU, c.bn));
  block.add<Conv2dNormActivation>(
      cna(expanded_, expanded_, c.kernel, c.stride, static_cast<int>(expanded_), Activation::SiLU, c.bn));
  block.add<SqueezeExcitation>(SqueezeExcitationConfig{.channels = expanded_, .squeeze_channels = squeeze_,
                                                       .activation = Activation::SiLU,
                                                       .gate = Activation::Sigmoid});
  block.add<Conv2dNormActivation>(cna(expanded_, c.out_channels, 1, 1, 1, Activation::None, c.bn));
  register_module("block", block);
  register_module("stochastic_depth", stochastic_depth);
}

Tensor MBConv::forward(const Tensor& x) {
  Tensor y = block.forward(x);
  return use_residual_ ? residual(y, x, stochastic_depth) : y;
}

FusedMBConv::FusedMBConv(const MBConvConfig& c, Rng& rng)
    : stochastic_depth(c.stochastic_depth_prob, rng), config_(c) {
  check_config(c, "FusedMBConv");
  use_residual_ = c.stride == 1 && c.in_channels == c.out_channels;
  expanded_ = adjust_channels(static_cast<double>(c.in_channels) * c.expand_ratio, 8);
  if (expanded_ != c.in_channels) {
    block.add<Conv2dNormActivation>(cna(c.in_channels, expanded_, c.kernel, c.stride, 1, Activation::SiLU, c.bn));
    block.add<Conv2dNormActivation>(cna(expanded_, c.out_channels, 1, 1, 1, Activation::None, c.bn));
  } else {
    block.add<Conv2dNormActivation>(
        cna(c.in_channels, c.out_channels, c.kernel, c.stride, 1, Activation::SiLU, c.bn));
  }
  register_module("block", block);
  register_module("stochastic_depth", stochastic_depth);
}

Tensor FusedMBConv::forward(const Tensor& x) {
  Tensor y = block.forward(x);
  return use_residual_ ? residual(y, x, stochastic_depth) : y;
}

}  // namespace omniloc
