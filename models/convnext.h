// ConvNeXt-T/S/B/L as torchvision 0.14 builds them (torchvision.models.convnext), member for member:
//
//   features.0     stem: Conv2d 3 -> C0, 4x4 stride 4, bias ["0"], LayerNorm2d(C0, 1e-6) ["1"]
//   features.1,3,5,7  stages: Sequential of CNBlock (layers/cn_block.h)
//   features.2,4,6    downsample: LayerNorm2d(Ci) ["0"], Conv2d Ci -> 2 Ci, 2x2 stride 2, bias ["1"]
//   avgpool        AdaptiveAvgPool2d(1)                -> descriptor [N, C3] (before the head's LayerNorm)
//   classifier     LayerNorm2d(C3) ["0"], Flatten ["1"], Linear(C3, classes) ["2"]
//
// Stochastic depth of global block i (of B): p_max * i / (B - 1), p_max = 0.1 / 0.4 / 0.5 / 0.5 (T/S/B/L).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "layers/cn_block.h"
#include "layers/pooling.h"
#include "layers/sequential.h"
#include "models/backbone.h"

namespace omniloc {

struct ConvNeXtStage {
  int64_t channels = 0;
  int blocks = 0;
};

struct ConvNeXtSpec {
  std::string arch;
  std::vector<ConvNeXtStage> stages;  // four; each stage after the first starts with a 2x downsample
  float stochastic_depth_prob = 0.0f;
  float layer_scale = 1e-6f;
};

// The spec of "convnext_tiny", "convnext_small", "convnext_base" or "convnext_large"; throws
// std::invalid_argument otherwise.
ConvNeXtSpec convnext_spec(const std::string& arch);

class ConvNeXt : public Backbone {
 public:
  ConvNeXt(const ConvNeXtSpec& spec, int num_classes);
  BackboneOutput forward(const Tensor& x) override;
  const std::string& arch() const override { return spec_.arch; }
  int num_classes() const override { return num_classes_; }
  int64_t descriptor_size() const override { return spec_.stages.back().channels; }
  // torchvision: trunc_normal(std 0.02, [-2, 2]) for every Conv2d and Linear weight, biases 0; LayerNorms 1/0;
  // layer_scale = spec.layer_scale.
  void reset_parameters(uint64_t seed) override;
  void reset_classifier(uint64_t seed) override;
  std::string classifier_prefix() const override { return "classifier.2"; }

  // Every CNBlock, in order (for tests that randomise layer_scale or switch to the reference path).
  std::vector<CNBlock*> blocks();

  Sequential features;
  AdaptiveAvgPool2d avgpool{1, 1};
  Sequential classifier;

 private:
  ConvNeXtSpec spec_;
  int num_classes_;
};

// make_convnext(arch, num_classes) is declared in models/families.h.

}  // namespace omniloc
