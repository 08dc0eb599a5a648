// EfficientNetV2-S/M/L as torchvision 0.14 builds them (torchvision.models.efficientnet), member for member:
//
//   features.0        Conv2dNormActivation 3 -> C0, 3x3 stride 2, BN(eps 1e-3, momentum 0.1), SiLU
//   features.1 .. K   stages: Sequential of FusedMBConv / MBConv (layers/mbconv.h); only a stage's first
//                     block has its stride and channel change
//   features.K+1      Conv2dNormActivation 1x1 -> 1280, BN, SiLU
//   avgpool           AdaptiveAvgPool2d(1)              -> descriptor [N, 1280]
//   classifier        Dropout(p) ["0"], Linear(1280, classes) ["1"]   (p = 0.2 / 0.3 / 0.4 for S/M/L)
//
// Stochastic depth of global block i (of B): 0.2 * i / B.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "layers/dropout.h"
#include "layers/pooling.h"
#include "layers/sequential.h"
#include "models/backbone.h"

namespace omniloc {

struct EfficientNetV2Stage {
  bool fused = false;
  double expand_ratio = 1.0;
  int kernel = 3;
  int stride = 1;
  int64_t in_channels = 0, out_channels = 0;
  int layers = 0;
};

struct EfficientNetV2Spec {
  std::string arch;
  std::vector<EfficientNetV2Stage> stages;
  float dropout = 0.2f;
  float stochastic_depth_prob = 0.2f;
  int64_t last_channels = 1280;
};

// "efficientnet_v2_s", "efficientnet_v2_m" or "efficientnet_v2_l"; throws std::invalid_argument otherwise.
EfficientNetV2Spec efficientnet_v2_spec(const std::string& arch);

class EfficientNetV2 : public Backbone {
 public:
  EfficientNetV2(const EfficientNetV2Spec& spec, int num_classes);
  BackboneOutput forward(const Tensor& x) override;
  const std::string& arch() const override { return spec_.arch; }
  int num_classes() const override { return num_classes_; }
  int64_t descriptor_size() const override { return spec_.last_channels; }
  // torchvision: kaiming_normal(fan_out) conv weights, conv biases 0; BN weight 1 bias 0 (fresh statistics);
  // Linear U(-1/sqrt(out), 1/sqrt(out)), bias 0.
  void reset_parameters(uint64_t seed) override;
  void reset_classifier(uint64_t seed) override;
  std::string classifier_prefix() const override { return "classifier.1"; }

  Sequential features;
  AdaptiveAvgPool2d avgpool{1, 1};
  Sequential classifier;

 private:
  EfficientNetV2Spec spec_;
  int num_classes_;
};

// make_efficientnet_v2(arch, num_classes) is declared in models/families.h.

}  // namespace omniloc
