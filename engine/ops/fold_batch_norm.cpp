#include "engine/ops/fold_batch_norm.h"

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace omniloc::ops {

namespace {
std::vector<float> channel_values(const Tensor& t, int64_t channels, const char* what, float fallback) {
  if (!t.defined()) return std::vector<float>(static_cast<size_t>(channels), fallback);
  if (t.numel() != channels)
    throw std::invalid_argument(std::string("fold_batch_norm: ") + what + " has shape " + shape_to_string(t.shape()) +
                                ", expected [" + std::to_string(channels) + "]");
  return t.to_vector();
}
}  // namespace

FoldedConv fold_batch_norm(const Tensor& conv_weight, const Tensor& conv_bias, const Tensor& bn_weight,
                           const Tensor& bn_bias, const Tensor& running_mean, const Tensor& running_var, float eps) {
  if (!conv_weight.defined() || conv_weight.dim() < 1)
    throw std::invalid_argument("fold_batch_norm: the conv weight must be [Cout, ...]");
  if (!running_mean.defined() || !running_var.defined())
    throw std::invalid_argument("fold_batch_norm: needs the running statistics");
  const int64_t cout = conv_weight.size(0);
  const int64_t per_channel = cout == 0 ? 0 : conv_weight.numel() / cout;
  const auto b = channel_values(conv_bias, cout, "conv bias", 0.0f);
  const auto gamma = channel_values(bn_weight, cout, "bn weight", 1.0f);
  const auto beta = channel_values(bn_bias, cout, "bn bias", 0.0f);
  const auto mean = channel_values(running_mean, cout, "running_mean", 0.0f);
  const auto var = channel_values(running_var, cout, "running_var", 1.0f);
  const std::vector<float> w = conv_weight.to_vector();

  FoldedConv out{Tensor::empty(conv_weight.shape()), Tensor::empty({cout})};
  float* pw = out.weight.data();
  float* pb = out.bias.data();
  for (int64_t c = 0; c < cout; ++c) {
    const double s = static_cast<double>(gamma[c]) / std::sqrt(static_cast<double>(var[c]) + eps);
    for (int64_t k = 0; k < per_channel; ++k) {
      const int64_t i = c * per_channel + k;
      pw[i] = static_cast<float>(w[i] * s);
    }
    pb[c] = static_cast<float>((static_cast<double>(b[c]) - mean[c]) * s + beta[c]);
  }
  return out;
}

}  // namespace omniloc::ops
