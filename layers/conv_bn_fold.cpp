#include "layers/conv_bn_fold.h"

#include <stdexcept>
#include <vector>

#include "engine/autograd.h"
#include "engine/ops.h"
#include "layers/activation.h"
#include "layers/layer_trace.h"

namespace omniloc {

bool ConvBnFold::can_fold(const Tensor& x, const Conv2d& conv, const BatchNorm2d& bn) {
  if (bn.is_training()) return false;
  return !any_requires_grad({&x, &conv.weight, &conv.bias, &bn.weight, &bn.bias});
}

void ConvBnFold::compute(const Conv2d& conv, const BatchNorm2d& bn) {
  if (conv.config().out_channels != bn.channels())
    throw std::invalid_argument("ConvBnFold: conv has " + std::to_string(conv.config().out_channels) +
                                " outputs but the BatchNorm " + std::to_string(bn.channels()) + " channels");
  std::vector<float> scale, shift;
  bn.folded_scale_shift(scale, shift);
  const Tensor w = conv.weight.contiguous();
  weight_ = Tensor::empty(w.shape());
  bias_ = Tensor::empty({bn.channels()});
  const int64_t per_out = w.numel() / w.size(0);
  const float* src = w.data();
  float* dst = weight_.data();
  const Tensor b = conv.bias.defined() ? conv.bias.contiguous() : Tensor();
  for (int64_t co = 0; co < w.size(0); ++co) {
    for (int64_t i = 0; i < per_out; ++i) dst[co * per_out + i] = src[co * per_out + i] * scale[co];
    const float conv_bias = b.defined() ? b.data()[co] : 0.0f;
    bias_.data()[co] = conv_bias * scale[co] + shift[co];
  }
  packed_.invalidate();
  valid_ = true;
}

const Tensor& ConvBnFold::folded_weight(const Conv2d& conv, const BatchNorm2d& bn) {
  if (!valid_ || !weight_.defined()) compute(conv, bn);
  return weight_;
}

const Tensor& ConvBnFold::folded_bias(const Conv2d& conv, const BatchNorm2d& bn) {
  if (!valid_) compute(conv, bn);
  return bias_;
}

void ConvBnFold::prepare_inference(Conv2d& conv, const BatchNorm2d& bn) {
  if (!conv.weight.has_storage()) return;  // done already
  compute(conv, bn);
  packed_.get(weight_, conv.options());
  release_if_packed();
  conv.weight.release_storage();
}

Tensor ConvBnFold::run_folded(const Tensor& x, const Conv2d& conv, const BatchNorm2d& bn, bool relu,
                              const Tensor& identity) {
  if (!valid_) compute(conv, bn);
  Tensor y = conv.forward_with(x, weight_, bias_, &packed_, relu, identity);
  release_if_packed();
  return y;
}

Tensor ConvBnFold::forward(const Tensor& x, const Conv2d& conv, BatchNorm2d& bn) {
  if (!can_fold(x, conv, bn)) return bn.forward(const_cast<Conv2d&>(conv).forward(x));
  return run_folded(x, conv, bn, /*relu=*/false, Tensor());
}

Tensor ConvBnFold::forward_relu(const Tensor& x, const Conv2d& conv, BatchNorm2d& bn, const Module& owner) {
  if (!can_fold(x, conv, bn)) return bn.forward_relu(const_cast<Conv2d&>(conv).forward(x), owner);
  Tensor y = run_folded(x, conv, bn, /*relu=*/true, Tensor());
  layer_trace::record_layer(owner, "ReLU", y, y);
  return y;
}

Tensor ConvBnFold::forward_add_relu(const Tensor& x, const Conv2d& conv, BatchNorm2d& bn, const Tensor& identity,
                                    const Module& owner) {
  if (!can_fold(x, conv, bn)) return bn.forward_add_relu(const_cast<Conv2d&>(conv).forward(x), identity, owner);
  if (any_requires_grad({&identity}))
    return apply_activation(Activation::ReLU, ops::add(forward(x, conv, bn), identity), owner);
  Tensor y = run_folded(x, conv, bn, /*relu=*/true, identity);
  layer_trace::record_layer(owner, "ReLU", y, y);
  return y;
}

bool ConvBnFold::fusable(Activation activation) {
  return activation == Activation::None || activation == Activation::ReLU || activation == Activation::Hardswish ||
         activation == Activation::SiLU;
}

Tensor ConvBnFold::forward_fused(const Tensor& x, const Conv2d& conv, BatchNorm2d& bn, Activation activation,
                                 const Tensor& identity, const Module& owner) {
  const bool with_identity = identity.defined();
  if (!fusable(activation) || !can_fold(x, conv, bn) || (with_identity && any_requires_grad({&identity}))) {
    if (activation == Activation::ReLU && !with_identity)  // here only unfoldable: the BatchNorm takes the ReLU
      return bn.forward_relu(const_cast<Conv2d&>(conv).forward(x), owner);
    Tensor y = forward(x, conv, bn);
    if (with_identity) y = ops::add(y, identity);
    return apply_activation(activation, y, owner);
  }
  if (!valid_) compute(conv, bn);
  const kernels::ConvActivation act = activation == Activation::ReLU        ? kernels::ConvActivation::Relu
                                      : activation == Activation::Hardswish ? kernels::ConvActivation::Hardswish
                                      : activation == Activation::SiLU      ? kernels::ConvActivation::Silu
                                                                            : kernels::ConvActivation::None;
  Tensor y = conv.forward_with(x, weight_, bias_, &packed_, act, identity);
  release_if_packed();
  if (activation != Activation::None) layer_trace::record_layer(owner, activation_type_name(activation), y, y);
  return y;
}

}  // namespace omniloc
