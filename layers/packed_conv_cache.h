// A layer's convolution weights packed for inference (ops::conv2d_inference), computed on first use and
// kept until invalidate(): the owner calls invalidate() from on_mode_change() (train(), eval(),
// load_state_dict() and Module::weights_changed() all reach it), exactly like the BN-folded weights.
// Only used in eval mode, where the weights do not change between calls.
#pragma once

#include "engine/kernels/conv2d.h"
#include "engine/kernels/linear_bf16.h"
#include "engine/ops.h"

namespace omniloc {

class PackedConvCache {
 public:
  const kernels::PackedConvWeights& get(const Tensor& weight, const ops::Conv2dOptions& options) {
    if (!valid_) {
      packed_ = ops::pack_conv2d_weight(weight, options);
      valid_ = true;
    }
    return packed_;
  }
  // Packed, and the panels are all the forward pass needs (the plain weights may be released).
  bool holds_weights() const { return valid_ && packed_.holds_weights(); }
  // A vector-input layer's [Cout, Cin] weights as bfloat16 rows for the BF16 GEMV (linear_bf16.h), made on first
  // use: BF16 inference reads half the bytes (EfficientNetV2-L's squeeze-excitation layers read 90 MB of FP32
  // weights per image).
  const kernels::LinearWeightsBf16& gemv_bf16(const Tensor& weight) {
    if (gemv_bf16_.empty()) gemv_bf16_ = kernels::LinearWeightsBf16(weight.data(), weight.size(0), weight.numel() / weight.size(0));
    return gemv_bf16_;
  }
  void invalidate() {
    valid_ = false;
    packed_ = {};
    gemv_bf16_ = {};
  }

 private:
  kernels::LinearWeightsBf16 gemv_bf16_;
  kernels::PackedConvWeights packed_;
  bool valid_ = false;
};

}  // namespace omniloc
