// torchvision.ops.misc.Conv2dNormActivation: Conv2d "0" (bias only without norm), BatchNorm2d "1" (optional),
// then an activation (no tensors, so no key). In eval mode the BN is folded into the conv (layers/conv_bn_fold.h).
#pragma once

#include <memory>

#include "layers/activation.h"
#include "layers/batch_norm.h"
#include "layers/conv2d.h"
#include "layers/conv_bn_fold.h"

namespace omniloc {

struct ConvNormActConfig {
  int64_t in_channels = 0, out_channels = 0;
  int kernel = 3;
  int stride = 1;
  int groups = 1;
  int dilation = 1;
  int padding = -1;  // -1: (kernel - 1) / 2 * dilation
  bool norm = true;
  BatchNormConfig bn = {};
  Activation activation = Activation::ReLU;
};

class Conv2dNormActivation : public Layer {
 public:
  explicit Conv2dNormActivation(const ConvNormActConfig& config);
  Tensor forward(const Tensor& x) override;
  // act(bn(conv(x)) + identity), the sum in the convolution's store when folded (an inverted-residual block's
  // projection and shortcut in one pass).
  Tensor forward_add(const Tensor& x, const Tensor& identity);

  Conv2d& conv() { return conv_; }
  BatchNorm2d* bn() { return bn_.get(); }  // null without norm
  const ConvNormActConfig& config() const { return config_; }
  // Folded weights (eval mode); for tests and for the FLOP counter's curiosity.
  ConvBnFold& fold() { return fold_; }

 protected:
  void on_mode_change() override { fold_.invalidate(); }
  void on_prepare_inference() override {
    if (bn_) fold_.prepare_inference(conv_, *bn_);
  }

 private:
  ConvNormActConfig config_;
  Conv2d conv_;
  std::unique_ptr<BatchNorm2d> bn_;
  ConvBnFold fold_;
};

}  // namespace omniloc
