#include "models/mobilenet_v3.h"

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

#include "engine/autograd.h"
#include "engine/kernels/conv2d_expand_depthwise.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/ops.h"
#include "layers/conv_norm_act.h"
#include "layers/dropout.h"
#include "layers/init.h"
#include "layers/layer_trace.h"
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
    : config_(c), use_residual_(c.stride == 1 && c.in_channels == c.out_channels) {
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

namespace {
kernels::ConvActivation conv_activation_of(Activation a) {
  return a == Activation::ReLU        ? kernels::ConvActivation::Relu
         : a == Activation::Hardswish ? kernels::ConvActivation::Hardswish
                                      : kernels::ConvActivation::None;
}
// OMNILOC_EXPAND_DEPTHWISE=0 in the environment runs the two convolutions one after the other (the A/B switch).
bool expand_depthwise_enabled() {
  static const bool on = [] {
    const char* e = std::getenv("OMNILOC_EXPAND_DEPTHWISE");
    return !(e && std::strcmp(e, "0") == 0);
  }();
  return on;
}

// The block's depthwise convolution on input x [N, Cin, H, W].
kernels::ConvGeometry depthwise_geometry(const InvertedResidualConfig& c, const Conv2d& depthwise, const Tensor& x) {
  const auto& o = depthwise.options();
  kernels::ConvGeometry g;
  g.batch = x.size(0), g.in_channels = g.out_channels = g.groups = c.expanded_channels;
  g.in_h = x.size(2), g.in_w = x.size(3);
  g.kernel_h = g.kernel_w = c.kernel;
  g.stride_h = o.stride_h, g.stride_w = o.stride_w, g.pad_h = o.pad_h, g.pad_w = o.pad_w;
  g.dilation_h = o.dilation_h, g.dilation_w = o.dilation_w;
  return g;
}
}  // namespace

bool InvertedResidual::fusable_convs(const Tensor& x) const {
  if (is_training() || layer_trace::shape_only() || !expand_depthwise_enabled()) return false;
  // In BF16 the 1x1s are the GEMM's (its rounding is what that precision promises); the fused kernel is FP32.
  if (kernels::packing_precision() != kernels::Precision::Fp32) return false;
  if (x.dim() != 4 || x.size(1) != config_.in_channels || !ConvBnFold::fusable(config_.activation)) return false;
  auto& layers = const_cast<Sequential&>(block);
  for (size_t i = 0; i < layers.size(); ++i) {
    auto* c = dynamic_cast<Conv2dNormActivation*>(&layers[i]);
    if (!c) continue;  // the squeeze-excitation
    if (!c->bn() || !ConvBnFold::can_fold(x, c->conv(), *c->bn())) return false;
  }
  return true;
}

bool InvertedResidual::expand_depthwise_pays(const Tensor& x) const {
  if (!has_expansion()) return false;
  auto& depthwise = const_cast<Sequential&>(block).get<Conv2dNormActivation>(1);
  return kernels::expand_depthwise_pays(depthwise_geometry(config_, depthwise.conv(), x));
}

bool InvertedResidual::whole_block_pays(const Tensor& x) const {
  if (config_.squeeze_excitation) return false;
  auto& depthwise = const_cast<Sequential&>(block).get<Conv2dNormActivation>(has_expansion() ? 1 : 0);
  return kernels::expand_depthwise_project_pays(depthwise_geometry(config_, depthwise.conv(), x));
}

bool InvertedResidual::fuses_expand_depthwise(const Tensor& x) const {
  return fusable_convs(x) && expand_depthwise_pays(x);
}

bool InvertedResidual::fuses_whole_block(const Tensor& x) const { return fusable_convs(x) && whole_block_pays(x); }

bool InvertedResidual::take_fused_weights() {
  if (fused_.ready) return true;
  const size_t dw = has_expansion() ? 1 : 0;
  std::vector<Conv2dNormActivation*> convs;  // expansion (if any), depthwise, projection (without SE)
  for (size_t i = 0; i < block.size(); ++i)
    if (auto* c = dynamic_cast<Conv2dNormActivation*>(&block[i])) convs.push_back(c);
  // Prepared for inference by an older call without the copies: the plain weights are gone, stay unfused.
  for (Conv2dNormActivation* c : convs)
    if (!c->conv().weight.has_storage()) return false;
  auto copy = [](const Tensor& t, std::vector<float>& out) {
    const Tensor c = t.contiguous();
    out.assign(c.data(), c.data() + c.numel());
  };
  auto folded = [&](Conv2dNormActivation& c, std::vector<float>& w, std::vector<float>& b) {
    copy(c.fold().folded_weight(c.conv(), *c.bn()), w);
    copy(c.fold().folded_bias(c.conv(), *c.bn()), b);
  };
  if (dw == 1) folded(*convs[0], fused_.expand_weight, fused_.expand_bias);
  folded(*convs[dw], fused_.depthwise_weight, fused_.depthwise_bias);
  if (!config_.squeeze_excitation) folded(*convs.back(), fused_.project_weight, fused_.project_bias);
  fused_.ready = true;
  return true;
}

void InvertedResidual::on_prepare_inference() {
  // The input size is not known yet: every 3x3 block that could fuse keeps the copies (MobileNetV3-L: the
  // expansion's and depthwise's of the blocks with one, and all three of those without squeeze-excitation; about
  // 1 MiB in all).
  if (config_.kernel == 3 && expand_depthwise_enabled() && (has_expansion() || !config_.squeeze_excitation))
    take_fused_weights();
}

Tensor InvertedResidual::forward_expand_depthwise(const Tensor& x, bool whole_block) {
  const size_t dw = has_expansion() ? 1 : 0;
  auto& depthwise = block.get<Conv2dNormActivation>(dw);
  const Tensor xc = x.contiguous();
  const kernels::ConvGeometry g = depthwise_geometry(config_, depthwise.conv(), xc);
  g.validate();
  const int64_t out_channels = whole_block ? config_.out_channels : g.out_channels;
  Tensor y = Tensor::empty({g.batch, out_channels, g.out_h(), g.out_w()});
  const bool residual = whole_block && use_residual_;
  if (residual && xc.shape() != y.shape())
    throw std::logic_error("InvertedResidual: a shortcut of shape " + shape_to_string(xc.shape()) + " for " +
                           shape_to_string(y.shape()));
  const kernels::ConvActivation act = conv_activation_of(config_.activation);
  // The profile's view: every convolution and activation reports, with its real shapes and MACs; the
  // expansion's before the kernel runs, so the fused kernel's time goes to the depthwise conv.
  layer_trace::Recorder* recorder = layer_trace::active_recorder();
  const char* act_name = activation_type_name(config_.activation);
  const Shape expanded = {g.batch, g.in_channels, g.in_h, g.in_w};
  const Shape depthwise_out = {g.batch, g.out_channels, g.out_h(), g.out_w()};
  auto report = [&](const Module* m, const char* type, const Shape& in, const Shape& out, const Tensor* weight,
                    int64_t groups, int64_t macs) {
    layer_trace::LayerEvent e;
    e.module = m, e.type = type, e.input_shape = in, e.output_shape = out, e.groups = groups, e.macs = macs;
    if (weight) e.weight_shape = weight->shape();
    recorder->on_layer(e);
  };
  if (recorder && dw == 1) {
    auto& expand = block.get<Conv2dNormActivation>(0);
    report(&expand.conv(), "Conv2d", xc.shape(), expanded, &expand.conv().weight, 1,
           g.batch * g.in_channels * g.in_h * g.in_w * config_.in_channels);
    report(&expand, act_name, expanded, expanded, nullptr, 1, 0);
  }
  kernels::expand_depthwise_forward(
      {.depthwise = g, .in_channels = config_.in_channels, .x = xc.data(),
       .expand_weight = dw == 1 ? fused_.expand_weight.data() : nullptr,
       .expand_bias = dw == 1 ? fused_.expand_bias.data() : nullptr, .expand_activation = act,
       .depthwise_weight = fused_.depthwise_weight.data(), .depthwise_bias = fused_.depthwise_bias.data(),
       .depthwise_activation = act, .project_weight = whole_block ? fused_.project_weight.data() : nullptr,
       .project_bias = whole_block ? fused_.project_bias.data() : nullptr,
       .residual = residual ? xc.data() : nullptr, .project_activation = kernels::ConvActivation::None,
       .out_channels = whole_block ? out_channels : 0, .y = y.data()});
  if (recorder) {
    report(&depthwise.conv(), "Conv2d", expanded, depthwise_out, &depthwise.conv().weight, g.groups,
           g.batch * g.out_channels * g.out_h() * g.out_w() * g.kernel_area());
    report(&depthwise, act_name, depthwise_out, depthwise_out, nullptr, 1, 0);
    if (whole_block) {
      auto& project = block.get<Conv2dNormActivation>(block.size() - 1);
      report(&project.conv(), "Conv2d", depthwise_out, y.shape(), &project.conv().weight, 1,
             y.numel() * g.out_channels);
    }
  }
  return y;
}

Tensor InvertedResidual::forward(const Tensor& x) {
  // The whole block as one kernel where it pays (no squeeze-excitation), else the expansion and the depthwise
  // conv as one (inference), else layer by layer.
  const bool fusable = fusable_convs(x);
  if (fusable && whole_block_pays(x) && take_fused_weights())
    return forward_expand_depthwise(x, /*whole_block=*/true);
  size_t first = 0;
  Tensor y = x;
  if (fusable && expand_depthwise_pays(x) && take_fused_weights()) {
    y = forward_expand_depthwise(x, /*whole_block=*/false);
    first = 2;
  }
  const size_t last = block.size() - 1;
  for (size_t i = first; i < last; ++i) y = block[i].forward(y);
  // The shortcut's sum in the projection's store (Conv2dNormActivation::forward_add) instead of a pass of its own.
  if (!use_residual_) return block[last].forward(y);
  return block.get<Conv2dNormActivation>(last).forward_add(y, x);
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
