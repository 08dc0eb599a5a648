#include "models/mobilenet_v3.h"

#include <algorithm>
#include <stdexcept>

#include "engine/ops.h"
#include "layers/conv_norm_act.h"
#include "layers/dropout.h"
#include "layers/init.h"
#include "layers/linear.h"
#include "layers/squeeze_excitation.h"
#include "models/families.h"

namespace omniloc {

namespace {
constexpr BatchNormConfig kBn{.eps = 0.001f, .momentum = 0.01f};

ConvNormActConfig cna(int64_t in, int64_t out, int kernel, int stride, int groups, Activation act) {
  return ConvNormActConfig{.in_channels = in, .out_channels = out, .kernel = kernel, .stride = stride,
                           .groups = groups, .bn = kBn, .activation = act};
}
}  // namespace

int64_t make_divisible(double v, int64_t divisor) {
  int64_t new_v = std::max<int64_t>(divisor, static_cast<int64_t>(v + divisor / 2.0) / divisor * divisor);
  if (static_cast<double>(new_v) < 0.9 * v) new_v += divisor;
  return new_v;
}

// ---- InvertedResidual -----------------------------------------------------------------------------------------

InvertedResidual::InvertedResidual(const InvertedResidualConfig& c)
    : use_residual_(c.stride == 1 && c.in_channels == c.out_channels) {
  if (c.stride != 1 && c.stride != 2) throw std::invalid_argument("InvertedResidual: stride must be 1 or 2");
  if (c.expanded_channels != c.in_channels)
    block.add<Conv2dNormActivation>(cna(c.in_channels, c.expanded_channels, 1, 1, 1, c.activation));
  block.add<Conv2dNormActivation>(
      cna(c.expanded_channels, c.expanded_channels, c.kernel, c.stride, static_cast<int>(c.expanded_channels),
          c.activation));
  if (c.squeeze_excitation)
    block.add<SqueezeExcitation>(SqueezeExcitationConfig{.channels = c.expanded_channels,
                                                         .squeeze_channels = make_divisible(c.expanded_channels / 4, 8),
                                                         .activation = Activation::ReLU,
                                                         .gate = Activation::Hardsigmoid});
  block.add<Conv2dNormActivation>(cna(c.expanded_channels, c.out_channels, 1, 1, 1, Activation::None));
  register_module("block", block);
}

Tensor InvertedResidual::forward(const Tensor& x) {
  if (!use_residual_) return block.forward(x);
  // The shortcut's sum in the projection's store (Conv2dNormActivation::forward_add) instead of a pass of its own.
  Tensor y = x;
  for (size_t i = 0; i + 1 < block.size(); ++i) y = block[i].forward(y);
  return block.get<Conv2dNormActivation>(block.size() - 1).forward_add(y, x);
}

// ---- spec ------------------------------------------------------------------------------------------------------

MobileNetV3Spec mobilenet_v3_spec(const std::string& arch) {
  constexpr Activation RE = Activation::ReLU, HS = Activation::Hardswish;
  using C = InvertedResidualConfig;
  // (in, kernel, expanded, out, SE, activation, stride), torchvision's _mobilenet_v3_conf.
  if (arch == "mobilenet_v3_large")
    return {arch,
            {C{16, 3, 16, 16, false, RE, 1}, C{16, 3, 64, 24, false, RE, 2}, C{24, 3, 72, 24, false, RE, 1},
             C{24, 5, 72, 40, true, RE, 2}, C{40, 5, 120, 40, true, RE, 1}, C{40, 5, 120, 40, true, RE, 1},
             C{40, 3, 240, 80, false, HS, 2}, C{80, 3, 200, 80, false, HS, 1}, C{80, 3, 184, 80, false, HS, 1},
             C{80, 3, 184, 80, false, HS, 1}, C{80, 3, 480, 112, true, HS, 1}, C{112, 3, 672, 112, true, HS, 1},
             C{112, 5, 672, 160, true, HS, 2}, C{160, 5, 960, 160, true, HS, 1}, C{160, 5, 960, 160, true, HS, 1}},
            1280};
  if (arch == "mobilenet_v3_small")
    return {arch,
            {C{16, 3, 16, 16, true, RE, 2}, C{16, 3, 72, 24, false, RE, 2}, C{24, 3, 88, 24, false, RE, 1},
             C{24, 5, 96, 40, true, HS, 2}, C{40, 5, 240, 40, true, HS, 1}, C{40, 5, 240, 40, true, HS, 1},
             C{40, 5, 120, 48, true, HS, 1}, C{48, 5, 144, 48, true, HS, 1}, C{48, 5, 288, 96, true, HS, 2},
             C{96, 5, 576, 96, true, HS, 1}, C{96, 5, 576, 96, true, HS, 1}},
            1024};
  throw std::invalid_argument("mobilenet_v3_spec: unknown architecture '" + arch + "'");
}

// ---- MobileNetV3 -----------------------------------------------------------------------------------------------

MobileNetV3::MobileNetV3(const MobileNetV3Spec& spec, int num_classes) : spec_(spec), num_classes_(num_classes) {
  if (num_classes <= 0) throw std::invalid_argument(spec.arch + ": num_classes must be positive");
  if (spec.blocks.empty()) throw std::invalid_argument(spec.arch + ": no blocks");
  features.add<Conv2dNormActivation>(cna(3, spec.blocks.front().in_channels, 3, 2, 1, Activation::Hardswish));
  for (const auto& b : spec.blocks) features.add<InvertedResidual>(b);
  const int64_t last_in = spec.blocks.back().out_channels;
  descriptor_size_ = 6 * last_in;
  features.add<Conv2dNormActivation>(cna(last_in, descriptor_size_, 1, 1, 1, Activation::Hardswish));
  classifier.add<Linear>(descriptor_size_, spec.last_channel);
  classifier.add<ActivationLayer>(Activation::Hardswish);
  classifier.add<Dropout>(0.2f, random());
  classifier.add<Linear>(spec.last_channel, num_classes);
  register_module("features", features);
  register_module("avgpool", avgpool);
  register_module("classifier", classifier);
  reset_parameters(0);
}

BackboneOutput MobileNetV3::forward(const Tensor& x) {
  if (x.dim() != 4 || x.size(1) != 3)
    throw std::invalid_argument(spec_.arch + ": input of shape " + shape_to_string(x.shape()) +
                                ", expected [N, 3, H, W]");
  BackboneOutput out;
  out.descriptor = ops::flatten(avgpool.forward(features.forward(x)), 1);
  out.logits = classifier.forward(out.descriptor);
  return out;
}

void MobileNetV3::reset_parameters(uint64_t seed) {
  Rng rng(seed);
  for (auto& [name, m] : named_modules()) {
    if (auto* c = dynamic_cast<Conv2d*>(m)) {
      init::kaiming_normal_fan_out_(c->weight, rng);
      if (c->bias.defined()) init::constant_(c->bias, 0.0f);
    } else if (auto* bn = dynamic_cast<BatchNorm2d*>(m)) {
      bn->reset_default();
    } else if (auto* l = dynamic_cast<Linear*>(m)) {
      init::normal_(l->weight, rng, 0.0f, 0.01f);
      init::constant_(l->bias, 0.0f);
    }
  }
  weights_changed();
}

void MobileNetV3::reset_classifier(uint64_t seed) {
  Rng rng(seed);
  Linear& last = classifier.get<Linear>(3);
  init::normal_(last.weight, rng, 0.0f, 0.01f);
  init::constant_(last.bias, 0.0f);
  weights_changed();
}

std::unique_ptr<Backbone> make_mobilenet_v3(const std::string& arch, int num_classes) {
  return std::make_unique<MobileNetV3>(mobilenet_v3_spec(arch), num_classes);
}

}  // namespace omniloc
