// EfficientNet(V2)'s two inverted-residual blocks, as torchvision.models.efficientnet builds them.
//
// MBConv (block.*, indices shift down when the expansion is absent):
//   0  Conv2dNormActivation 1x1 in -> exp, BN, SiLU          (only when exp != in)
//   1  Conv2dNormActivation k x k stride s, groups exp, BN, SiLU   (depthwise)
//   2  SqueezeExcitation(exp, squeeze = max(1, in / 4)), SiLU then Sigmoid   (fc1, fc2)
//   3  Conv2dNormActivation 1x1 exp -> out, BN, no activation
// FusedMBConv:
//   exp != in:  0  Conv2dNormActivation k x k stride s in -> exp, BN, SiLU;  1  1x1 exp -> out, BN
//   exp == in:  0  Conv2dNormActivation k x k stride s in -> out, BN, SiLU   (no projection, no SE)
// Both: out = input + StochasticDepth(block(input)) when stride 1 and in == out, else block(input).
// exp = adjust_channels(in * expand_ratio, 8), torchvision's _make_divisible.
#pragma once

#include <cstdint>

#include "engine/random.h"
#include "layers/batch_norm.h"
#include "layers/layer.h"
#include "layers/sequential.h"
#include "layers/stochastic_depth.h"

namespace omniloc {

// torchvision's _MBConvConfig.adjust_channels, i.e. _make_divisible(v, divisor) with min_value = divisor:
// the nearest multiple of divisor, at least divisor, never more than 10% below v.
int64_t adjust_channels(double v, int64_t divisor);

struct MBConvConfig {
  double expand_ratio = 1.0;
  int kernel = 3;
  int stride = 1;
  int64_t in_channels = 0, out_channels = 0;
  float stochastic_depth_prob = 0.0f;
  BatchNormConfig bn{.eps = 1e-3f, .momentum = 0.1f};  // EfficientNetV2's partial(BatchNorm2d, eps=1e-3)
};

class MBConv : public Layer {
 public:
  MBConv(const MBConvConfig& config, Rng& rng);
  Tensor forward(const Tensor& x) override;
  bool use_residual() const { return use_residual_; }
  int64_t expanded_channels() const { return expanded_; }
  int64_t squeeze_channels() const { return squeeze_; }

  Sequential block;
  StochasticDepth stochastic_depth;

 private:
  MBConvConfig config_;
  int64_t expanded_, squeeze_;
  bool use_residual_;
};

class FusedMBConv : public Layer {
 public:
  FusedMBConv(const MBConvConfig& config, Rng& rng);
  Tensor forward(const Tensor& x) override;
  bool use_residual() const { return use_residual_; }
  int64_t expanded_channels() const { return expanded_; }

  Sequential block;
  StochasticDepth stochastic_depth;

 private:
  MBConvConfig config_;
  int64_t expanded_;
  bool use_residual_;
};

}  // namespace omniloc
