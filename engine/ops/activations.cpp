// Activations: y = f(x) element-wise; backward gx = gy * f'(x), with f' evaluated from the saved input x.
// The math (and PyTorch's conventions at the kinks) lives in engine/kernels/pointwise.h.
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
    record_op(kernels::unary_name(op), {x}, y, [x, op](const Tensor& grad_output) {
      const Tensor gy = grad_output.contiguous();
      Tensor gx = Tensor::empty(x.shape());
      kernels::unary_backward(op, x.data(), gy.data(), gx.data(), x.numel());
      accumulate_grad_owned(x, std::move(gx));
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
