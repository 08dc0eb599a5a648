// torchvision.ops.misc.SqueezeExcitation: scale = gate(fc2(act(fc1(avgpool(x))))), out = x * scale,
// with fc1 [squeeze, C, 1, 1] and fc2 [C, squeeze, 1, 1] 1x1 convs with bias ("fc1.weight", "fc1.bias", ...).
// MobileNetV3: act ReLU, gate Hardsigmoid. EfficientNet(V2): act SiLU, gate Sigmoid.
#pragma once

#include "layers/activation.h"
#include "layers/conv2d.h"

namespace omniloc {

struct SqueezeExcitationConfig {
  int64_t channels = 0;
  int64_t squeeze_channels = 0;
  Activation activation = Activation::ReLU;
  Activation gate = Activation::Hardsigmoid;
};

class SqueezeExcitation : public Layer {
 public:
  explicit SqueezeExcitation(const SqueezeExcitationConfig& config);
  Tensor forward(const Tensor& x) override;
  // The per-channel scale [N, C, 1, 1] alone (before the multiply).
  Tensor scale(const Tensor& x);

  Conv2d fc1, fc2;

 private:
  SqueezeExcitationConfig config_;
};

}  // namespace omniloc
