#include "layers/batch_norm.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include "engine/ops.h"
#include "layers/layer_trace.h"

namespace omniloc {

BatchNorm2d::BatchNorm2d(int64_t channels, const BatchNormConfig& config) : channels_(channels), config_(config) {
  if (channels <= 0) throw std::invalid_argument("BatchNorm2d: bad channel count " + std::to_string(channels));
  weight = Tensor::ones({channels}).set_requires_grad(true);
  bias = Tensor::zeros({channels}).set_requires_grad(true);
  running_mean = Tensor::zeros({channels});
  running_var = Tensor::ones({channels});
  num_batches_tracked = Tensor::zeros({});
  register_parameter("weight", weight);
  register_parameter("bias", bias);
  register_buffer("running_mean", running_mean);
  register_buffer("running_var", running_var);
  register_buffer("num_batches_tracked", num_batches_tracked);
}

Tensor BatchNorm2d::run(const Tensor& x, bool relu, const Tensor& identity) {
  if (x.dim() < 2 || x.size(1) != channels_)
    throw std::invalid_argument("BatchNorm2d(" + std::to_string(channels_) + "): input of shape " +
                                shape_to_string(x.shape()));
  if (is_training()) num_batches_tracked.data()[0] += 1.0f;
  const ops::BatchNormOptions options{
      .training = is_training(), .momentum = config_.momentum, .eps = config_.eps, .relu = relu};
  Tensor y = identity.defined()
                 ? ops::batch_norm_add_relu(x, weight, bias, running_mean, running_var, identity, options)
                 : ops::batch_norm(x, weight, bias, running_mean, running_var, options);
  layer_trace::record_layer(*this, "BatchNorm2d", x, y);
  return y;
}

Tensor BatchNorm2d::forward(const Tensor& x) { return run(x, /*relu=*/false); }

Tensor BatchNorm2d::forward_relu(const Tensor& x, const Module& owner) {
  Tensor y = run(x, /*relu=*/true);
  layer_trace::record_layer(owner, "ReLU", y, y);
  return y;
}

Tensor BatchNorm2d::forward_add_relu(const Tensor& x, const Tensor& identity, const Module& owner) {
  Tensor y = run(x, /*relu=*/true, identity);
  layer_trace::record_layer(owner, "ReLU", y, y);
  return y;
}

void BatchNorm2d::reset_default() {
  weight.fill_(1.0f);
  bias.fill_(0.0f);
  running_mean.fill_(0.0f);
  running_var.fill_(1.0f);
  num_batches_tracked.fill_(0.0f);
}

void BatchNorm2d::folded_scale_shift(std::vector<float>& scale, std::vector<float>& shift) const {
  Tensor w = weight.contiguous(), b = bias.contiguous(), m = running_mean.contiguous(),
         v = running_var.contiguous();
  scale.resize(channels_);
  shift.resize(channels_);
  for (int64_t c = 0; c < channels_; ++c) {
    const double s = static_cast<double>(w.data()[c]) / std::sqrt(static_cast<double>(v.data()[c]) + config_.eps);
    scale[c] = static_cast<float>(s);
    shift[c] = static_cast<float>(static_cast<double>(b.data()[c]) - static_cast<double>(m.data()[c]) * s);
  }
}

}  // namespace omniloc
