// ResNet / ResNeXt as torchvision 0.14 builds them (torchvision.models.resnet, v1.5: the stride sits on the
// 3x3), member for member:
//
//   conv1 7x7/2 p3 3->64 (no bias), bn1, ReLU, maxpool 3/2 p1
//   layer1..layer4  Sequential of blocks, planes 64/128/256/512, strides 1/2/2/2
//   avgpool AdaptiveAvgPool2d(1)            -> descriptor [N, 512 * expansion]
//   fc Linear(512 * expansion, classes)
//
// BasicBlock (resnet18/34, expansion 1): conv1 3x3/s, bn1, ReLU, conv2 3x3, bn2, + identity, ReLU.
// Bottleneck (resnet50/101/152, resnext*, expansion 4): conv1 1x1, bn1, ReLU, conv2 3x3/s groups G, bn2, ReLU,
// conv3 1x1, bn3, + identity, ReLU; width = planes * width_per_group / 64 * G. The first block of a stage whose
// stride or channel count changes has downsample = [conv 1x1/s (no bias) "0", BN "1"].
// In eval mode every conv+bn pair runs BN-folded (layers/conv_bn_fold.h).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "layers/batch_norm.h"
#include "layers/conv2d.h"
#include "layers/conv_bn_fold.h"
#include "layers/conv_norm_act.h"
#include "layers/linear.h"
#include "layers/pooling.h"
#include "layers/sequential.h"
#include "models/backbone.h"

namespace omniloc {

struct ResNetSpec {
  std::string arch;
  bool bottleneck = true;
  std::vector<int> blocks;  // per stage (4)
  int groups = 1;
  int width_per_group = 64;
};

// The spec of a torchvision name (resnet18/34/50/101/152, resnext50_32x4d, resnext101_32x8d,
// resnext101_64x4d, wide_resnet50_2, wide_resnet101_2); throws std::invalid_argument otherwise.
ResNetSpec resnet_spec(const std::string& arch);

struct ResidualBlockConfig {
  int64_t in_channels = 0;
  int64_t planes = 0;
  int stride = 1;
  int groups = 1;
  int width_per_group = 64;
};

class BasicBlock : public Layer {
 public:
  static constexpr int kExpansion = 1;
  explicit BasicBlock(const ResidualBlockConfig& config);
  Tensor forward(const Tensor& x) override;

  Conv2d conv1;
  BatchNorm2d bn1;
  Conv2d conv2;
  BatchNorm2d bn2;
  std::unique_ptr<Conv2dNormActivation> downsample;  // null when the identity fits

 protected:
  void on_mode_change() override;
  void on_prepare_inference() override;

 private:
  ConvBnFold fold1_, fold2_;
};

// One Bottleneck for ResNet-50/101/152 and ResNeXt (groups > 1).
class Bottleneck : public Layer {
 public:
  static constexpr int kExpansion = 4;
  explicit Bottleneck(const ResidualBlockConfig& config);
  Tensor forward(const Tensor& x) override;

  Conv2d conv1;
  BatchNorm2d bn1;
  Conv2d conv2;
  BatchNorm2d bn2;
  Conv2d conv3;
  BatchNorm2d bn3;
  std::unique_ptr<Conv2dNormActivation> downsample;

 protected:
  void on_mode_change() override;
  void on_prepare_inference() override;

 private:
  ConvBnFold fold1_, fold2_, fold3_;
};

class ResNet : public Backbone {
 public:
  ResNet(const ResNetSpec& spec, int num_classes);
  BackboneOutput forward(const Tensor& x) override;
  const std::string& arch() const override { return spec_.arch; }
  int num_classes() const override { return num_classes_; }
  int64_t descriptor_size() const override { return 512 * (spec_.bottleneck ? 4 : 1); }
  // torchvision: kaiming_normal(fan_out, relu) for convs, BN weight 1 / bias 0, fc nn.Linear's default.
  void reset_parameters(uint64_t seed) override;
  void reset_classifier(uint64_t seed) override;
  std::string classifier_prefix() const override { return "fc"; }

  Conv2d conv1;
  BatchNorm2d bn1;
  MaxPool2d maxpool{3, 2, 1};
  Sequential layer1, layer2, layer3, layer4;
  AdaptiveAvgPool2d avgpool{1, 1};
  Linear fc;

 protected:
  void on_mode_change() override { stem_fold_.invalidate(); }
  void on_prepare_inference() override { stem_fold_.prepare_inference(conv1, bn1); }

 private:
  ResNetSpec spec_;
  int num_classes_;
  ConvBnFold stem_fold_;
};

}  // namespace omniloc
