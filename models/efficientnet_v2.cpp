#include "models/efficientnet_v2.h"

#include <cmath>
#include <stdexcept>

#include "engine/ops.h"
#include "layers/batch_norm.h"
#include "layers/conv2d.h"
#include "layers/conv_norm_act.h"
#include "layers/init.h"
#include "layers/linear.h"
#include "layers/mbconv.h"
#include "models/families.h"

namespace omniloc {

EfficientNetV2Spec efficientnet_v2_spec(const std::string& arch) {
  // torchvision's _efficientnet_conf: (expand_ratio, kernel, stride, in, out, layers) per stage.
  auto F = [](double e, int k, int s, int64_t i, int64_t o, int n) { return EfficientNetV2Stage{true, e, k, s, i, o, n}; };
  auto M = [](double e, int k, int s, int64_t i, int64_t o, int n) { return EfficientNetV2Stage{false, e, k, s, i, o, n}; };
  if (arch == "efficientnet_v2_s")
    return {arch,
            {F(1, 3, 1, 24, 24, 2), F(4, 3, 2, 24, 48, 4), F(4, 3, 2, 48, 64, 4), M(4, 3, 2, 64, 128, 6),
             M(6, 3, 1, 128, 160, 9), M(6, 3, 2, 160, 256, 15)},
            0.2f};
  if (arch == "efficientnet_v2_m")
    return {arch,
            {F(1, 3, 1, 24, 24, 3), F(4, 3, 2, 24, 48, 5), F(4, 3, 2, 48, 80, 5), M(4, 3, 2, 80, 160, 7),
             M(6, 3, 1, 160, 176, 14), M(6, 3, 2, 176, 304, 18), M(6, 3, 1, 304, 512, 5)},
            0.3f};
  if (arch == "efficientnet_v2_l")
    return {arch,
            {F(1, 3, 1, 32, 32, 4), F(4, 3, 2, 32, 64, 7), F(4, 3, 2, 64, 96, 7), M(4, 3, 2, 96, 192, 10),
             M(6, 3, 1, 192, 224, 19), M(6, 3, 2, 224, 384, 25), M(6, 3, 1, 384, 640, 7)},
            0.4f};
  throw std::invalid_argument("unknown EfficientNetV2 architecture '" + arch +
                              "' (known: efficientnet_v2_s, efficientnet_v2_m, efficientnet_v2_l)");
}

EfficientNetV2::EfficientNetV2(const EfficientNetV2Spec& spec, int num_classes)
    : spec_(spec), num_classes_(num_classes) {
  if (num_classes <= 0) throw std::invalid_argument(spec.arch + ": num_classes must be positive");
  const BatchNormConfig bn{.eps = 1e-3f, .momentum = 0.1f};
  features.add<Conv2dNormActivation>(ConvNormActConfig{.in_channels = 3,
                                                       .out_channels = spec.stages.front().in_channels,
                                                       .kernel = 3, .stride = 2, .bn = bn,
                                                       .activation = Activation::SiLU});
  int total = 0;
  for (const auto& s : spec.stages) total += s.layers;
  int block_id = 0;
  for (const auto& s : spec.stages) {
    auto& stage = features.add<Sequential>();
    for (int b = 0; b < s.layers; ++b, ++block_id) {
      MBConvConfig c{.expand_ratio = s.expand_ratio, .kernel = s.kernel, .stride = b == 0 ? s.stride : 1,
                     .in_channels = b == 0 ? s.in_channels : s.out_channels, .out_channels = s.out_channels,
                     .stochastic_depth_prob =
                         static_cast<float>(double(spec.stochastic_depth_prob) * block_id / total),
                     .bn = bn};
      if (s.fused)
        stage.add<FusedMBConv>(c, random());
      else
        stage.add<MBConv>(c, random());
    }
  }
  features.add<Conv2dNormActivation>(ConvNormActConfig{.in_channels = spec.stages.back().out_channels,
                                                       .out_channels = spec.last_channels, .kernel = 1,
                                                       .bn = bn, .activation = Activation::SiLU});
  classifier.add<Dropout>(spec.dropout, random());
  classifier.add<Linear>(spec.last_channels, num_classes);
  register_module("features", features);
  register_module("avgpool", avgpool);
  register_module("classifier", classifier);
  reset_parameters(0);
}

BackboneOutput EfficientNetV2::forward(const Tensor& x) {
  if (x.dim() != 4 || x.size(1) != 3)
    throw std::invalid_argument(spec_.arch + ": input of shape " + shape_to_string(x.shape()) +
                                ", expected [N, 3, H, W]");
  if (x.size(2) < 1 || x.size(3) < 1)
    throw std::invalid_argument(spec_.arch + ": empty input " + shape_to_string(x.shape()));
  Tensor pooled = avgpool.forward(features.forward(x));
  BackboneOutput out;
  out.descriptor = ops::flatten(pooled, 1);
  out.logits = classifier.forward(out.descriptor);
  return out;
}

namespace {
void init_linear(Linear& fc, Rng& rng) {
  const float range = 1.0f / std::sqrt(static_cast<float>(fc.out_features()));
  init::uniform_(fc.weight, rng, -range, range);
  if (fc.bias.defined()) fc.bias.fill_(0.0f);
}
}  // namespace

void EfficientNetV2::reset_parameters(uint64_t seed) {
  Rng rng(seed);
  for (auto& [name, m] : named_modules()) {
    if (auto* conv = dynamic_cast<Conv2d*>(m)) {
      init::kaiming_normal_fan_out_(conv->weight, rng);
      if (conv->bias.defined()) conv->bias.fill_(0.0f);
    } else if (auto* bnl = dynamic_cast<BatchNorm2d*>(m)) {
      bnl->reset_default();
    } else if (auto* fc = dynamic_cast<Linear*>(m)) {
      init_linear(*fc, rng);
    }
  }
  weights_changed();  // drops every folded conv+BN cache
}

void EfficientNetV2::reset_classifier(uint64_t seed) {
  Rng rng(seed);
  init_linear(classifier.get<Linear>(1), rng);
  weights_changed();
}

std::unique_ptr<Backbone> make_efficientnet_v2(const std::string& arch, int num_classes) {
  return std::make_unique<EfficientNetV2>(efficientnet_v2_spec(arch), num_classes);
}

}  // namespace omniloc
