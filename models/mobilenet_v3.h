// MobileNetV3-Large / -Small as torchvision 0.14 builds them (torchvision.models.mobilenetv3), member for member:
//
//   features.0        Conv2dNormActivation 3x3/2, 3 -> 16, BN, Hardswish
//   features.1..n     InvertedResidual, each with `block` = Sequential of, in order and re-indexed from 0:
//                       expand 1x1 + BN + act (only if expanded != in), depthwise kxk/s + BN + act,
//                       SqueezeExcitation (ReLU, Hardsigmoid; squeeze = make_divisible(expanded / 4, 8)),
//                       project 1x1 + BN (no act); + input when stride 1 and in == out
//   features.n+1      Conv2dNormActivation 1x1, last -> 6 * last, BN, Hardswish
//   avgpool           AdaptiveAvgPool2d(1)          -> descriptor [N, 960] (large) / [N, 576] (small)
//   classifier        0 Linear(960, 1280), 1 Hardswish, 2 Dropout(0.2), 3 Linear(1280, classes)
// Every BN: eps 0.001, momentum 0.01.
#pragma once

#include <string>
#include <vector>

#include "layers/activation.h"
#include "layers/pooling.h"
#include "layers/sequential.h"
#include "models/backbone.h"

namespace omniloc {

struct InvertedResidualConfig {
  int64_t in_channels = 0;
  int kernel = 3;
  int64_t expanded_channels = 0;
  int64_t out_channels = 0;
  bool squeeze_excitation = false;
  Activation activation = Activation::ReLU;  // ReLU ("RE") or Hardswish ("HS")
  int stride = 1;
};

// torchvision's _make_divisible(v, divisor): the nearest multiple of divisor, at least divisor, never below 90%.
int64_t make_divisible(double v, int64_t divisor);

class InvertedResidual : public Layer {
 public:
  explicit InvertedResidual(const InvertedResidualConfig& config);
  Tensor forward(const Tensor& x) override;
  bool uses_residual() const { return use_residual_; }
  // Whether an inference forward on x runs the expansion and the depthwise conv as one fused kernel
  // (kernels::expand_depthwise_forward: the expanded map never goes to memory) instead of one after the other.
  bool fuses_expand_depthwise(const Tensor& x) const;
  // Whether it runs the whole block so (a block without squeeze-excitation: expansion if any, depthwise,
  // projection and shortcut in one kernel; neither the expanded map nor the depthwise output go to memory).
  bool fuses_whole_block(const Tensor& x) const;

  Sequential block;

 protected:
  void on_mode_change() override { fused_ = {}; }
  // Parents before children: the BN-folded copies are taken before the convs release their weights.
  void on_prepare_inference() override;

 private:
  // The expansion's and the depthwise conv's BN-folded weights and biases, for the fused kernel; taken on the
  // first fused forward (or by on_prepare_inference) and dropped by on_mode_change.
  // The projection's too for a block without squeeze-excitation (the whole-block kernel).
  struct FusedWeights {
    std::vector<float> expand_weight, expand_bias, depthwise_weight, depthwise_bias, project_weight, project_bias;
    bool ready = false;
  };
  bool has_expansion() const { return config_.expanded_channels != config_.in_channels; }
  bool fusable_convs(const Tensor& x) const;  // every conv of the block BN-folded, in FP32 inference
  bool expand_depthwise_pays(const Tensor& x) const;  // on x's size (fuses_expand_depthwise without the above)
  bool whole_block_pays(const Tensor& x) const;       // the same for fuses_whole_block
  bool take_fused_weights();
  Tensor forward_expand_depthwise(const Tensor& x, bool whole_block);

  InvertedResidualConfig config_;
  bool use_residual_;
  FusedWeights fused_;
};

struct MobileNetV3Spec {
  std::string arch;
  std::vector<InvertedResidualConfig> blocks;
  int64_t last_channel = 1280;  // the classifier's hidden width
};

// "mobilenet_v3_large" or "mobilenet_v3_small"; throws std::invalid_argument otherwise.
MobileNetV3Spec mobilenet_v3_spec(const std::string& arch);

class MobileNetV3 : public Backbone {
 public:
  MobileNetV3(const MobileNetV3Spec& spec, int num_classes);
  BackboneOutput forward(const Tensor& x) override;
  const std::string& arch() const override { return spec_.arch; }
  int num_classes() const override { return num_classes_; }
  int64_t descriptor_size() const override { return descriptor_size_; }
  // torchvision: kaiming_normal(fan_out) for convs with zero bias, BN 1/0, Linear normal(0, 0.01) with zero bias.
  void reset_parameters(uint64_t seed) override;
  void reset_classifier(uint64_t seed) override;
  std::string classifier_prefix() const override { return "classifier.3"; }

  Sequential features;
  AdaptiveAvgPool2d avgpool{1, 1};
  Sequential classifier;

 private:
  MobileNetV3Spec spec_;
  int num_classes_;
  int64_t descriptor_size_;
};

}  // namespace omniloc
