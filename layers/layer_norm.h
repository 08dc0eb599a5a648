// ConvNeXt's two LayerNorms, both with parameters "weight" and "bias" [C] (initialised 1 and 0, as nn.LayerNorm):
//   LayerNorm2d  torchvision.models.convnext.LayerNorm2d: x [N, C, H, W] normalised over C at every pixel
//                (torchvision permutes to NHWC and back; ops::layer_norm_channels does it in place in NCHW).
//   LayerNorm    nn.LayerNorm(C): x [..., C] normalised over the last dimension. CNBlock holds one as
//                "block.2" and, on its NCHW fast path, applies the same weights over channels instead.
#pragma once

#include "layers/layer.h"

namespace omniloc {

class LayerNorm2d : public Layer {
 public:
  explicit LayerNorm2d(int64_t channels, float eps = 1e-6f);
  Tensor forward(const Tensor& x) override;  // x [N, C, H, W]
  void reset_default();                      // weight 1, bias 0
  int64_t channels() const { return channels_; }
  float eps() const { return eps_; }

  Tensor weight, bias;

 private:
  int64_t channels_;
  float eps_;
};

class LayerNorm : public Layer {
 public:
  explicit LayerNorm(int64_t features, float eps = 1e-6f);
  Tensor forward(const Tensor& x) override;  // x [..., C]
  // The same normalisation applied over dim 1 of an NCHW tensor (CNBlock's fast path).
  Tensor forward_channels(const Tensor& x);
  void reset_default();
  int64_t features() const { return features_; }
  float eps() const { return eps_; }

  Tensor weight, bias;

 private:
  int64_t features_;
  float eps_;
};

}  // namespace omniloc
