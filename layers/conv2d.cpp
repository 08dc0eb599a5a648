#include "layers/conv2d.h"

#include <stdexcept>
#include <string>

#include "engine/autograd.h"
#include "engine/kernels/gemm_bf16.h"
#include "layers/init.h"
#include "layers/layer_trace.h"

namespace omniloc {

Conv2d::Conv2d(const Conv2dConfig& config) : config_(config) {
  if (config.in_channels <= 0 || config.out_channels <= 0 || config.kernel_h <= 0 || config.kernel_w <= 0 ||
      config.stride <= 0 || config.dilation <= 0 || config.groups <= 0 || config.in_channels % config.groups ||
      config.out_channels % config.groups)
    throw std::invalid_argument("Conv2d: bad configuration in=" + std::to_string(config.in_channels) +
                                " out=" + std::to_string(config.out_channels) +
                                " groups=" + std::to_string(config.groups));
  const int pad_h = config.padding >= 0 ? config.padding : (config.kernel_h - 1) / 2 * config.dilation;
  const int pad_w = config.padding >= 0 ? config.padding : (config.kernel_w - 1) / 2 * config.dilation;
  config_.padding = pad_h == pad_w ? pad_h : config.padding;
  options_ = ops::Conv2dOptions{.stride_h = config.stride, .stride_w = config.stride, .pad_h = pad_h,
                                .pad_w = pad_w, .dilation_h = config.dilation, .dilation_w = config.dilation,
                                .groups = config.groups};
  weight = Tensor::zeros({config.out_channels, config.in_channels / config.groups, config.kernel_h, config.kernel_w});
  weight.set_requires_grad(true);
  register_parameter("weight", weight);
  if (config.bias) {
    bias = Tensor::zeros({config.out_channels});
    bias.set_requires_grad(true);
    register_parameter("bias", bias);
  }
  Rng rng(0);
  reset_default(rng);
}

Tensor Conv2d::forward(const Tensor& x) { return forward_with(x, weight, bias, is_training() ? nullptr : &packed_); }

Tensor Conv2d::forward_with(const Tensor& x, const Tensor& w, const Tensor& b, PackedConvCache* packed,
                            bool relu, const Tensor& residual) const {
  return forward_with(x, w, b, packed, relu ? kernels::ConvActivation::Relu : kernels::ConvActivation::None,
                      residual);
}

Tensor Conv2d::forward_with(const Tensor& x, const Tensor& w, const Tensor& b, PackedConvCache* packed,
                            kernels::ConvActivation activation, const Tensor& residual) const {
  if (x.dim() != 4 || x.size(1) != config_.in_channels)
    throw std::invalid_argument("Conv2d(" + std::to_string(config_.in_channels) + " -> " +
                                std::to_string(config_.out_channels) + "): input of shape " +
                                shape_to_string(x.shape()) + ", expected [N, " +
                                std::to_string(config_.in_channels) + ", H, W]");
  const auto& o = options_;
  if (layer_trace::shape_only()) {  // the FLOP counter's dry run: the shape without the kernel
    Tensor y = Tensor::zeros(layer_trace::conv2d_output_shape(x.shape(), weight.shape(), o.stride_h, o.stride_w,
                                                              o.pad_h, o.pad_w, o.dilation_h, o.dilation_w));
    layer_trace::record_conv(*this, x, y, weight, o.groups, config_.bias);
    return y;
  }
  const bool inference = packed != nullptr && !any_requires_grad({&x, &w, &b, &residual});
  if ((activation != kernels::ConvActivation::None || residual.defined()) && !inference)
    throw std::logic_error("Conv2d: a fused activation or residual needs the inference path");
  // A pooled vector in BF16 inference: the GEMV on bfloat16 weight rows (the squeeze-excitation layers).
  if (inference && config_.vector_input && kernels::packing_precision() == kernels::Precision::Bf16 &&
      activation == kernels::ConvActivation::None && !residual.defined() && x.size(2) == 1 && x.size(3) == 1 &&
      o.groups == 1 && weight.size(2) == 1 && weight.size(3) == 1) {
    const Tensor xc = x.contiguous();
    Tensor y = Tensor::empty({x.size(0), config_.out_channels, 1, 1});
    kernels::linear_forward_bf16(packed->gemv_bf16(w), xc.data(), x.size(0), b.defined() ? b.data() : nullptr,
                                 y.data());
    layer_trace::record_conv(*this, x, y, weight, o.groups, config_.bias);
    return y;
  }
  static const kernels::PackedConvWeights kPlainWeights;  // nothing packed: the kernels read `w` itself
  Tensor y = inference ? ops::conv2d_inference(x, w, config_.vector_input ? kPlainWeights : packed->get(w, o), b, o,
                                               activation, residual)
                       : ops::conv2d(x, w, b, o);
  layer_trace::record_conv(*this, x, y, weight, o.groups, config_.bias);
  return y;
}

Tensor Conv2d::forward_fused_activation(const Tensor& x, kernels::ConvActivation activation) {
  if (is_training() || config_.vector_input || layer_trace::shape_only() || any_requires_grad({&x, &weight, &bias}))
    return Tensor();
  return forward_with(x, weight, bias, &packed_, activation, Tensor());
}

void Conv2d::on_prepare_inference() {
  if (!weight.has_storage() || config_.vector_input) return;
  packed_.get(weight, options_);
  if (packed_.holds_weights()) weight.release_storage();
}

void Conv2d::reset_default(Rng& rng) { init::torch_default_(weight, config_.bias ? &bias : nullptr, rng); }

}  // namespace omniloc
