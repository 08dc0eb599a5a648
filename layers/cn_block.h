// torchvision's ConvNeXt block (torchvision.models.convnext.CNBlock), member for member:
//
//   layer_scale  [dim, 1, 1]                 (a parameter, registered first as in torchvision's state_dict)
//   block.0      Conv2d dim -> dim, 7x7, padding 3, groups dim, bias    (depthwise)
//   block.1      Permute NCHW -> NHWC
//   block.2      LayerNorm(dim, eps 1e-6)   over the last dimension
//   block.3      Linear(dim -> 4 dim)
//   block.4      GELU (exact)
//   block.5      Linear(4 dim -> dim)
//   block.6      Permute NHWC -> NCHW
//   out = input + StochasticDepth(layer_scale * block(input))
//
// forward() computes the same thing without leaving NCHW: the LayerNorm runs over channels and the two
// Linears run as 1x1 convolutions (GEMMs over channels) with the Linear weights viewed as [out, in, 1, 1],
// which saves two full-tensor transposes per block. In eval mode without a tape, layer_scale is also folded
// into the second Linear (ls * (W h + b) = (ls W) h + ls b) and both run on weights packed once. forward_reference() runs `block` literally (permutes and
// all), as torchvision does; the tests check the two agree.
#pragma once

#include <vector>

#include "engine/random.h"
#include "layers/conv2d.h"
#include "layers/layer.h"
#include "layers/layer_norm.h"
#include "layers/linear.h"
#include "layers/packed_conv_cache.h"
#include "layers/sequential.h"
#include "layers/stochastic_depth.h"

namespace omniloc {

// torchvision.ops.misc.Permute: a parameter-free reordering of dimensions (contiguous result).
class Permute : public Layer {
 public:
  explicit Permute(std::vector<int64_t> dims) : dims_(std::move(dims)) {}
  Tensor forward(const Tensor& x) override;

 private:
  std::vector<int64_t> dims_;
};

struct CNBlockConfig {
  int64_t dim = 0;
  float layer_scale = 1e-6f;            // initial value of every layer_scale entry
  float stochastic_depth_prob = 0.0f;  // of this block (0.5 * i / (blocks - 1) for ConvNeXt-L)
};

class CNBlock : public Layer {
 public:
  CNBlock(const CNBlockConfig& config, Rng& rng);
  Tensor forward(const Tensor& x) override;  // x [N, dim, H, W], the NCHW fast path
  Tensor forward_reference(const Tensor& x);  // torchvision's literal NHWC path

  Conv2d& dwconv() { return block.get<Conv2d>(0); }
  LayerNorm& norm() { return block.get<LayerNorm>(2); }
  Linear& pwconv1() { return block.get<Linear>(3); }
  Linear& pwconv2() { return block.get<Linear>(5); }
  const CNBlockConfig& config() const { return config_; }

  Tensor layer_scale;
  Sequential block;
  StochasticDepth stochastic_depth;

 protected:
  void on_mode_change() override;
  // Packs both 1x1 GEMMs now and releases the two Linears' plain weights (the panels replace them).
  void on_prepare_inference() override;

 private:
  // Eval mode without a tape: the two 1x1 GEMMs on weights packed once, layer_scale folded into the second.
  Tensor forward_inference(const Tensor& x);
  void pack_inference_weights();

  CNBlockConfig config_;
  PackedConvCache pw1_packed_, pw2_packed_;
  Tensor pw1_weight_, pw2_weight_, pw2_bias_;  // [out, in, 1, 1] views / layer_scale-folded copies
  bool inference_ready_ = false;
};

}  // namespace omniloc
