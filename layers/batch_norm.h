// nn.BatchNorm2d: parameters "weight", "bias" [C]; buffers "running_mean", "running_var" [C] and
// "num_batches_tracked" (PyTorch's int64 scalar; held here as a float tensor of shape [] so every state_dict
// key is a member: exact up to 2^24 batches; models/state_dict.cpp writes it as I64).
// Training: batch statistics, running stats updated (momentum convention of PyTorch), counter + 1.
// Eval: running statistics. folded_scale_shift() gives y = x * scale + shift for folding into a conv.
#pragma once

#include <vector>

#include "layers/layer.h"

namespace omniloc {

struct BatchNormConfig {
  float eps = 1e-5f;
  float momentum = 0.1f;
};

class BatchNorm2d : public Layer {
 public:
  explicit BatchNorm2d(int64_t channels, const BatchNormConfig& config = {});
  Tensor forward(const Tensor& x) override;
  // relu(forward(x)) as one op (ops::BatchNormOptions::relu: one pass forward, no ReLU backward), reported to the
  // layer trace as this BatchNorm2d and then a ReLU of `owner`'s, as apply_activation would.
  Tensor forward_relu(const Tensor& x, const Module& owner);
  // relu(forward(x) + identity) as one op (ops::batch_norm_add_relu: a residual block's end), reported as
  // forward_relu is (the sum, as ops::add, is not reported).
  Tensor forward_add_relu(const Tensor& x, const Tensor& identity, const Module& owner);
  void reset_default();  // weight 1, bias 0, running mean 0, var 1, counter 0

  // scale = weight / sqrt(running_var + eps), shift = bias - running_mean * scale, computed in double.
  void folded_scale_shift(std::vector<float>& scale, std::vector<float>& shift) const;

  int64_t channels() const { return channels_; }
  const BatchNormConfig& config() const { return config_; }
  // For BatchNorm recalibration (localization/trainer.cpp): a cumulative average sets 1/(k+1) per batch.
  void set_momentum(float momentum) { config_.momentum = momentum; }
  int64_t batches_tracked() const { return static_cast<int64_t>(num_batches_tracked.item()); }

  Tensor weight, bias, running_mean, running_var, num_batches_tracked;

 private:
  Tensor run(const Tensor& x, bool relu, const Tensor& identity = Tensor());
  int64_t channels_;
  BatchNormConfig config_;
};

}  // namespace omniloc
