#include "layers/layer_norm.h"

#include <stdexcept>
#include <string>

#include "engine/ops.h"
#include "layers/layer_trace.h"

namespace omniloc {

namespace {
void make_affine(Module& m, int64_t c, Tensor& weight, Tensor& bias, const char* what) {
  if (c <= 0) throw std::invalid_argument(std::string(what) + ": bad channel count " + std::to_string(c));
  weight = Tensor::ones({c});
  bias = Tensor::zeros({c});
  weight.set_requires_grad(true);
  bias.set_requires_grad(true);
  (void)m;
}
}  // namespace

LayerNorm2d::LayerNorm2d(int64_t channels, float eps) : channels_(channels), eps_(eps) {
  make_affine(*this, channels, weight, bias, "LayerNorm2d");
  register_parameter("weight", weight);
  register_parameter("bias", bias);
}

Tensor LayerNorm2d::forward(const Tensor& x) {
  if (x.dim() != 4 || x.size(1) != channels_)
    throw std::invalid_argument("LayerNorm2d(" + std::to_string(channels_) + "): input of shape " +
                                shape_to_string(x.shape()) + ", expected [N, " + std::to_string(channels_) +
                                ", H, W]");
  Tensor y = ops::layer_norm_channels(x, weight, bias, eps_);
  layer_trace::record_layer(*this, "LayerNorm2d", x, y);
  return y;
}

void LayerNorm2d::reset_default() {
  weight.fill_(1.0f);
  bias.fill_(0.0f);
}

LayerNorm::LayerNorm(int64_t features, float eps) : features_(features), eps_(eps) {
  make_affine(*this, features, weight, bias, "LayerNorm");
  register_parameter("weight", weight);
  register_parameter("bias", bias);
}

Tensor LayerNorm::forward(const Tensor& x) {
  if (x.dim() < 1 || x.size(-1) != features_)
    throw std::invalid_argument("LayerNorm(" + std::to_string(features_) + "): input of shape " +
                                shape_to_string(x.shape()) + ", expected [..., " + std::to_string(features_) + "]");
  Tensor y = ops::layer_norm(x, weight, bias, eps_);
  layer_trace::record_layer(*this, "LayerNorm", x, y);
  return y;
}

Tensor LayerNorm::forward_channels(const Tensor& x) {
  if (x.dim() != 4 || x.size(1) != features_)
    throw std::invalid_argument("LayerNorm(" + std::to_string(features_) + ") over channels: input of shape " +
                                shape_to_string(x.shape()));
  Tensor y = ops::layer_norm_channels(x, weight, bias, eps_);
  layer_trace::record_layer(*this, "LayerNorm", x, y);
  return y;
}

void LayerNorm::reset_default() {
  weight.fill_(1.0f);
  bias.fill_(0.0f);
}

}  // namespace omniloc
