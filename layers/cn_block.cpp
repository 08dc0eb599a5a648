#include "layers/cn_block.h"

#include <stdexcept>
#include <string>

#include "engine/autograd.h"
#include "engine/ops.h"
#include "layers/activation.h"
#include "layers/layer_trace.h"

namespace omniloc {

Tensor Permute::forward(const Tensor& x) { return ops::permute(x, dims_); }

CNBlock::CNBlock(const CNBlockConfig& config, Rng& rng)
    : stochastic_depth(config.stochastic_depth_prob, rng), config_(config) {
  const int64_t dim = config.dim;
  if (dim <= 0) throw std::invalid_argument("CNBlock: bad dim " + std::to_string(dim));
  layer_scale = Tensor::full({dim, 1, 1}, config.layer_scale);
  layer_scale.set_requires_grad(true);
  register_parameter("layer_scale", layer_scale);
  block.add<Conv2d>(Conv2dConfig{.in_channels = dim, .out_channels = dim, .kernel_h = 7, .kernel_w = 7,
                                 .padding = 3, .groups = static_cast<int>(dim), .bias = true});
  block.add<Permute>(std::vector<int64_t>{0, 2, 3, 1});
  block.add<LayerNorm>(dim, 1e-6f);
  block.add<Linear>(dim, 4 * dim);
  block.add<ActivationLayer>(Activation::GELU);
  block.add<Linear>(4 * dim, dim);
  block.add<Permute>(std::vector<int64_t>{0, 3, 1, 2});
  register_module("block", block);
  register_module("stochastic_depth", stochastic_depth);
}

namespace {
// A Linear over channels of an NCHW tensor: the 1x1 convolution with weight [out, in] viewed as [out, in, 1, 1].
Tensor linear_over_channels(Linear& fc, const Tensor& x) {
  Tensor y;
  if (layer_trace::shape_only()) {
    y = Tensor::zeros({x.size(0), fc.out_features(), x.size(2), x.size(3)});
  } else {
    Tensor w = ops::reshape(fc.weight, {fc.out_features(), fc.in_features(), 1, 1});
    y = ops::conv2d(x, w, fc.bias, {});
  }
  layer_trace::record_linear(fc, x, y, fc.weight, fc.bias.defined());
  return y;
}
}  // namespace

void CNBlock::on_mode_change() {
  pw1_packed_.invalidate();
  pw2_packed_.invalidate();
  pw1_weight_ = pw2_weight_ = pw2_bias_ = Tensor();
  inference_ready_ = false;
}

void CNBlock::pack_inference_weights() {
  Linear& fc1 = pwconv1();
  Linear& fc2 = pwconv2();
  {
    NoGradGuard no_grad;
    pw1_weight_ = ops::reshape(fc1.weight, {fc1.out_features(), fc1.in_features(), 1, 1}).contiguous();
    const Tensor scale = ops::reshape(layer_scale, {config_.dim, 1});  // one factor per output row
    pw2_weight_ = ops::reshape(ops::mul(fc2.weight, scale), {fc2.out_features(), fc2.in_features(), 1, 1});
    pw2_bias_ = fc2.bias.defined() ? ops::mul(fc2.bias, ops::reshape(layer_scale, {config_.dim}))
                                   : Tensor::zeros({config_.dim});
    pw1_packed_.get(pw1_weight_, {});
    pw2_packed_.get(pw2_weight_, {});
    // The scaled copy is only the packing's input: the panels replace it (pw1_weight_ is a view, free).
    // (release_storage: straight back to the system, not into the activation cache).
    if (pw2_packed_.holds_weights()) {
      pw2_weight_.release_storage();
      pw2_weight_ = Tensor();
    }
    inference_ready_ = true;
  }
}

void CNBlock::on_prepare_inference() {
  if (!inference_ready_) pack_inference_weights();
  if (pw1_packed_.holds_weights()) {
    pw1_weight_ = Tensor();  // a view of fc1.weight: it would keep the storage alive
    pwconv1().weight.release_storage();
  }
  if (pw2_packed_.holds_weights()) pwconv2().weight.release_storage();
}

Tensor CNBlock::forward_inference(const Tensor& x) {
  Linear& fc1 = pwconv1();
  Linear& fc2 = pwconv2();
  if (!inference_ready_) pack_inference_weights();
  Tensor h = dwconv().forward(x);
  h = norm().forward_channels(h);
  Tensor y = ops::conv2d_inference(h, pw1_weight_, pw1_packed_.get(pw1_weight_, {}), fc1.bias, {});
  layer_trace::record_linear(fc1, h, y, fc1.weight, fc1.bias.defined());
  Tensor& g = ops::gelu_(y);  // in place: y is this block's own temporary
  layer_trace::record_layer(block[4], "GELU", g, g);
  h = ops::conv2d_inference(g, pw2_weight_, pw2_packed_.get(pw2_weight_, {}), pw2_bias_, {});
  layer_trace::record_linear(fc2, g, h, fc2.weight, fc2.bias.defined());
  return ops::add(stochastic_depth.forward(h), x);
}

Tensor CNBlock::forward(const Tensor& x) {
  if (x.dim() != 4 || x.size(1) != config_.dim)
    throw std::invalid_argument("CNBlock(" + std::to_string(config_.dim) + "): input of shape " +
                                shape_to_string(x.shape()) + ", expected [N, " + std::to_string(config_.dim) +
                                ", H, W]");
  if (!is_training() && !layer_trace::shape_only() &&
      !any_requires_grad({&x, &layer_scale, &pwconv1().weight, &pwconv1().bias, &pwconv2().weight,
                          &pwconv2().bias, &dwconv().weight, &dwconv().bias, &norm().weight, &norm().bias}))
    return forward_inference(x);
  Tensor h = dwconv().forward(x);
  h = norm().forward_channels(h);
  h = linear_over_channels(pwconv1(), h);
  Tensor g = ops::gelu(h);
  layer_trace::record_layer(block[4], "GELU", h, g);
  h = linear_over_channels(pwconv2(), g);
  Tensor scaled = ops::mul(h, layer_scale);
  return ops::add(stochastic_depth.forward(scaled), x);
}

Tensor CNBlock::forward_reference(const Tensor& x) {
  Tensor scaled = ops::mul(layer_scale, block.forward(x));
  return ops::add(stochastic_depth.forward(scaled), x);
}

}  // namespace omniloc
