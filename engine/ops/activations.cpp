// Activations: y = f(x) element-wise; backward gx = gy * f'(x).
// The math (and PyTorch's conventions at the kinks) lives in engine/kernels/pointwise.h.
// What the backward keeps (engine/autograd.h SavedTensor): x, as its recipe when x is recomputable (a
// BatchNorm's output: its saved input times a per-channel scale plus shift), so that neither x nor y stays
// alive for the backward; the output y is then recomputable too, for the next layer to save. When x is a
// plain buffer, ReLU and ReLU6 keep their output y instead (f'(x) is a function of y: y > 0 <=> x > 0 and
// 0 < y < 6 <=> 0 < x < 6, so kernels::unary_backward evaluated at y is the same mask): y is the next layer's
// input, kept anyway.
#include <stdexcept>
#include <string>

#include "engine/autograd.h"
#include "engine/kernels/pointwise.h"
#include "engine/ops.h"

namespace omniloc::ops {

namespace {

using kernels::Unary;

Tensor unary_op(Unary op, const Tensor& input) {
  const Tensor x = input.contiguous();
  Tensor y = Tensor::empty(x.shape());
  // ---- forward: y = f(x)
  kernels::unary_forward(op, x.data(), y.data(), x.numel());
  // ---- backward: gx = gy * f'(x)
  if (any_requires_grad({&x})) {
    const GradTarget target(x);
    const SavedTensor sx(x);
    // ReLU / ReLU6 of a kept buffer keep their output instead (it is the next layer's input, saved anyway).
    const bool keep_output = (op == Unary::Relu || op == Unary::Relu6) && !sx.recomputed();
    const SavedTensor saved = keep_output ? SavedTensor::keep(y) : sx;
    record_op(kernels::unary_name(op), y, [saved, target, op](const Tensor& grad_output) {
      const Tensor gy = grad_output.contiguous();
      const Tensor v = saved.values();
      Tensor gx = Tensor::empty(v.shape());
      kernels::unary_backward(op, v.data(), gy.data(), gx.data(), v.numel());
      accumulate_grad_owned(target, std::move(gx));
    });
    // y = f(x) again from what the backward keeps anyway (x's buffer or recipe); not for a ReLU that keeps y.
    if (!keep_output)
      register_recompute(y, sx.depth() + 1, [sx, op](float* out) {
        const Tensor v = sx.values();
        kernels::unary_forward(op, v.data(), out, v.numel());
      });
  }
  return y;
}

Tensor& unary_inplace(Unary op, Tensor& x) {
  if (grad_mode_enabled() && x.requires_grad())
    throw std::invalid_argument(std::string(kernels::unary_name(op)) +
                                "_: in-place activation on a tensor that requires grad (use the out-of-place op)");
  if (!x.is_contiguous()) {
    x.copy_(unary_op(op, x.detach()));
    return x;
  }
  kernels::unary_forward(op, x.data(), x.data(), x.numel());
  return x;
}

}  // namespace

Tensor relu(const Tensor& x) { return unary_op(Unary::Relu, x); }
Tensor relu6(const Tensor& x) { return unary_op(Unary::Relu6, x); }
Tensor hardswish(const Tensor& x) { return unary_op(Unary::Hardswish, x); }
Tensor hardsigmoid(const Tensor& x) { return unary_op(Unary::Hardsigmoid, x); }
Tensor silu(const Tensor& x) { return unary_op(Unary::Silu, x); }
Tensor sigmoid(const Tensor& x) { return unary_op(Unary::Sigmoid, x); }
Tensor gelu(const Tensor& x) { return unary_op(Unary::Gelu, x); }

Tensor& relu_(Tensor& x) { return unary_inplace(Unary::Relu, x); }
Tensor& relu6_(Tensor& x) { return unary_inplace(Unary::Relu6, x); }
Tensor& hardswish_(Tensor& x) { return unary_inplace(Unary::Hardswish, x); }
Tensor& hardsigmoid_(Tensor& x) { return unary_inplace(Unary::Hardsigmoid, x); }
Tensor& silu_(Tensor& x) { return unary_inplace(Unary::Silu, x); }
Tensor& sigmoid_(Tensor& x) { return unary_inplace(Unary::Sigmoid, x); }
Tensor& gelu_(Tensor& x) { return unary_inplace(Unary::Gelu, x); }

}  // namespace omniloc::ops
