#include "models/convnext.h"

#include <stdexcept>

#include "engine/ops.h"
#include "layers/init.h"
#include "layers/layer_norm.h"
#include "layers/linear.h"
#include "models/families.h"

namespace omniloc {

ConvNeXtSpec convnext_spec(const std::string& arch) {
  // torchvision.models.convnext: CNBlockConfig(input_channels, out_channels, num_layers) per stage.
  if (arch == "convnext_tiny") return {arch, {{96, 3}, {192, 3}, {384, 9}, {768, 3}}, 0.1f};
  if (arch == "convnext_small") return {arch, {{96, 3}, {192, 3}, {384, 27}, {768, 3}}, 0.4f};
  if (arch == "convnext_base") return {arch, {{128, 3}, {256, 3}, {512, 27}, {1024, 3}}, 0.5f};
  if (arch == "convnext_large") return {arch, {{192, 3}, {384, 3}, {768, 27}, {1536, 3}}, 0.5f};
  throw std::invalid_argument("unknown ConvNeXt architecture '" + arch +
                              "' (known: convnext_tiny, convnext_small, convnext_base, convnext_large)");
}

ConvNeXt::ConvNeXt(const ConvNeXtSpec& spec, int num_classes) : spec_(spec), num_classes_(num_classes) {
  if (num_classes <= 0) throw std::invalid_argument(spec.arch + ": num_classes must be positive");
  const int64_t c0 = spec.stages.front().channels;
  auto& stem = features.add<Sequential>();
  stem.add<Conv2d>(Conv2dConfig{.in_channels = 3, .out_channels = c0, .kernel_h = 4, .kernel_w = 4, .stride = 4,
                                .padding = 0, .bias = true});
  stem.add<LayerNorm2d>(c0, 1e-6f);

  int total = 0;
  for (const auto& s : spec.stages) total += s.blocks;
  int block_id = 0;
  for (size_t si = 0; si < spec.stages.size(); ++si) {
    const auto& st = spec.stages[si];
    auto& stage = features.add<Sequential>();
    for (int b = 0; b < st.blocks; ++b, ++block_id) {
      // torchvision: stochastic_depth_prob * stage_block_id / (total_stage_blocks - 1.0)
      const float p = total > 1 ? static_cast<float>(double(spec.stochastic_depth_prob) * block_id / (total - 1.0))
                                : 0.0f;
      stage.add<CNBlock>(CNBlockConfig{.dim = st.channels, .layer_scale = spec.layer_scale,
                                       .stochastic_depth_prob = p},
                         random());
    }
    if (si + 1 < spec.stages.size()) {
      const int64_t next = spec.stages[si + 1].channels;
      auto& down = features.add<Sequential>();
      down.add<LayerNorm2d>(st.channels, 1e-6f);
      down.add<Conv2d>(Conv2dConfig{.in_channels = st.channels, .out_channels = next, .kernel_h = 2,
                                    .kernel_w = 2, .stride = 2, .padding = 0, .bias = true});
    }
  }
  const int64_t last = spec.stages.back().channels;
  classifier.add<LayerNorm2d>(last, 1e-6f);
  classifier.add<Flatten>(1);
  classifier.add<Linear>(last, num_classes);
  register_module("features", features);
  register_module("avgpool", avgpool);
  register_module("classifier", classifier);
  reset_parameters(0);
}

BackboneOutput ConvNeXt::forward(const Tensor& x) {
  if (x.dim() != 4 || x.size(1) != 3)
    throw std::invalid_argument(spec_.arch + ": input of shape " + shape_to_string(x.shape()) +
                                ", expected [N, 3, H, W]");
  if (x.size(2) < 32 || x.size(3) < 32)
    throw std::invalid_argument(spec_.arch + ": input " + shape_to_string(x.shape()) +
                                " is smaller than 32x32 (the network downsamples 32x)");
  Tensor pooled = avgpool.forward(features.forward(x));
  BackboneOutput out;
  out.descriptor = ops::flatten(pooled, 1);
  out.logits = classifier.forward(pooled);
  return out;
}

std::vector<CNBlock*> ConvNeXt::blocks() {
  std::vector<CNBlock*> out;
  for (auto& [name, m] : named_modules())
    if (auto* b = dynamic_cast<CNBlock*>(m)) out.push_back(b);
  return out;
}

void ConvNeXt::reset_parameters(uint64_t seed) {
  Rng rng(seed);
  for (auto& [name, m] : named_modules()) {
    if (auto* conv = dynamic_cast<Conv2d*>(m)) {
      init::trunc_normal_(conv->weight, rng, 0.02f);
      if (conv->bias.defined()) conv->bias.fill_(0.0f);
    } else if (auto* fc = dynamic_cast<Linear*>(m)) {
      init::trunc_normal_(fc->weight, rng, 0.02f);
      if (fc->bias.defined()) fc->bias.fill_(0.0f);
    } else if (auto* ln = dynamic_cast<LayerNorm*>(m)) {
      ln->reset_default();
    } else if (auto* ln2 = dynamic_cast<LayerNorm2d*>(m)) {
      ln2->reset_default();
    } else if (auto* blk = dynamic_cast<CNBlock*>(m)) {
      blk->layer_scale.fill_(spec_.layer_scale);
    }
  }
  weights_changed();
}

void ConvNeXt::reset_classifier(uint64_t seed) {
  Rng rng(seed);
  auto& fc = classifier.get<Linear>(2);
  init::trunc_normal_(fc.weight, rng, 0.02f);
  fc.bias.fill_(0.0f);
  weights_changed();
}

std::unique_ptr<Backbone> make_convnext(const std::string& arch, int num_classes) {
  return std::make_unique<ConvNeXt>(convnext_spec(arch), num_classes);
}

}  // namespace omniloc
