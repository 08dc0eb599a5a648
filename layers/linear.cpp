#include "layers/linear.h"

#include <stdexcept>
#include <string>

#include "engine/autograd.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/ops.h"
#include "layers/init.h"
#include "layers/layer_trace.h"

namespace omniloc {

Linear::Linear(int64_t in_features, int64_t out_features, bool with_bias) : in_(in_features), out_(out_features) {
  if (in_features <= 0 || out_features <= 0)
    throw std::invalid_argument("Linear: bad size " + std::to_string(in_features) + " -> " +
                                std::to_string(out_features));
  weight = Tensor::zeros({out_features, in_features});
  weight.set_requires_grad(true);
  register_parameter("weight", weight);
  if (with_bias) {
    bias = Tensor::zeros({out_features});
    bias.set_requires_grad(true);
    register_parameter("bias", bias);
  }
  Rng rng(0);
  reset_default(rng);
}

Tensor Linear::forward(const Tensor& x) {
  if (x.dim() < 1 || x.size(-1) != in_)
    throw std::invalid_argument("Linear(" + std::to_string(in_) + " -> " + std::to_string(out_) +
                                "): input of shape " + shape_to_string(x.shape()));
  if (layer_trace::shape_only()) {
    Shape s = x.shape();
    s.back() = out_;
    Tensor y = Tensor::zeros(s);
    layer_trace::record_linear(*this, x, y, weight, bias.defined());
    return y;
  }
  if (!is_training() && !any_requires_grad({&x, &weight, &bias})) {
    const kernels::LinearWeightsInt8* w8 = int8_weights();
    const kernels::LinearWeightsBf16* w16 = w8 ? nullptr : bf16_weights();
    if (w8 || w16) {
      const Tensor xc = x.contiguous();
      Shape s = x.shape();
      s.back() = out_;
      Tensor y = Tensor::empty(s);
      const float* b = bias.defined() ? bias.data() : nullptr;
      if (w8) kernels::linear_forward_int8(*w8, xc.data(), xc.numel() / in_, b, y.data());
      else kernels::linear_forward_bf16(*w16, xc.data(), xc.numel() / in_, b, y.data());
      layer_trace::record_linear(*this, x, y, weight, bias.defined());
      return y;
    }
  }
  Tensor y = ops::linear(x, weight, bias);
  layer_trace::record_linear(*this, x, y, weight, bias.defined());
  return y;
}

const kernels::LinearWeightsInt8* Linear::int8_weights() {
  if (int8_.empty()) {
    if (!kernels::linear_int8_enabled() || !weight.has_storage()) return nullptr;
    const Tensor w = weight.contiguous();
    int8_ = kernels::LinearWeightsInt8(w.data(), out_, in_);
  }
  return &int8_;
}

const kernels::LinearWeightsBf16* Linear::bf16_weights() {
  if (bf16_.empty()) {
    if (kernels::packing_precision() != kernels::Precision::Bf16 || !weight.has_storage()) return nullptr;
    const Tensor w = weight.contiguous();
    bf16_ = kernels::LinearWeightsBf16(w.data(), out_, in_);
  }
  return &bf16_;
}

void Linear::on_prepare_inference() {
  if (!weight.has_storage()) return;
  if (kernels::linear_int8_enabled()) int8_weights();
  else if (kernels::packing_precision() == kernels::Precision::Bf16) bf16_weights();
  else return;
  weight.release_storage();
}

void Linear::reset_default(Rng& rng) { init::torch_default_(weight, bias.defined() ? &bias : nullptr, rng); }

}  // namespace omniloc
