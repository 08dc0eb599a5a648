// nn.Conv2d: parameters "weight" [out, in/groups, kh, kw] and, when `bias`, "bias" [out].
#pragma once

#include "engine/ops.h"
#include "engine/random.h"
#include "layers/layer.h"
#include "layers/packed_conv_cache.h"

namespace omniloc {

struct Conv2dConfig {
  int64_t in_channels = 0, out_channels = 0;
  int kernel_h = 1, kernel_w = 1;
  int stride = 1;
  int padding = -1;  // -1: torchvision's "same-ish" default (k - 1) / 2 * dilation
  int dilation = 1;
  int groups = 1;
  bool bias = true;
  // The input is always one pixel per image (a squeeze-excitation's pooled vector): the forward pass is a
  // matrix-vector product that reads the plain weights once, so inference keeps them as they are instead of
  // packing GEMM panels (which a vector would only waste: 31 of 32 tile columns padding).
  bool vector_input = false;
};

class Conv2d : public Layer {
 public:
  explicit Conv2d(const Conv2dConfig& config);
  Tensor forward(const Tensor& x) override;
  // Runs the convolution with other weights of this layer's geometry (the BN-folded ones in eval mode).
  // With `packed` (the caller's cache for `weight`) and nothing requiring grad, it runs the inference
  // kernels on the packed weights, with max(0, .) fused in when `relu` (else relu must be false).
  // `residual` (inference path only) is added before the ReLU.
  Tensor forward_with(const Tensor& x, const Tensor& weight, const Tensor& bias, PackedConvCache* packed = nullptr,
                      bool relu = false, const Tensor& residual = Tensor()) const;
  // The same with any of the inference kernels' fused activations (ReLU, Hardswish; None with a residual).
  Tensor forward_with(const Tensor& x, const Tensor& weight, const Tensor& bias, PackedConvCache* packed,
                      kernels::ConvActivation activation, const Tensor& residual) const;
  // On the inference path (eval mode, nothing requiring grad), this layer's convolution with `activation` in its
  // store, for a model whose Conv2d is followed by a plain activation layer (AlexNet's ReLUs): the same values as
  // the two layers, one pass less over the map. Elsewhere (training, a tape, the FLOP counter's dry run, a
  // vector-input layer) an undefined tensor, and the caller runs the two layers.
  Tensor forward_fused_activation(const Tensor& x, kernels::ConvActivation activation);
  void reset_default(Rng& rng);  // nn.Conv2d.reset_parameters

  const Conv2dConfig& config() const { return config_; }
  const ops::Conv2dOptions& options() const { return options_; }

  Tensor weight;
  Tensor bias;  // undefined without bias

 protected:
  void on_mode_change() override { packed_.invalidate(); }
  // Packs the weights (unless a parent, e.g. a BN fold, has taken them over) and releases the plain copy
  // when the panels hold it.
  void on_prepare_inference() override;

 private:
  Conv2dConfig config_;
  PackedConvCache packed_;  // this layer's own weights, eval mode only
  ops::Conv2dOptions options_;
};

}  // namespace omniloc
