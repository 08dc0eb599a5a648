// conv2d: forward and backward (grad input, grad weight, grad bias) over the kernels in
// engine/kernels/conv2d.h. Shapes: x [N, Cin, H, W], weight [Cout, Cin/G, Kh, Kw], bias [Cout] -> [N, Cout, Ho, Wo].
#include <stdexcept>
#include <string>

#include "engine/autograd.h"
#include "engine/kernels/conv2d.h"
#include "engine/ops.h"

namespace omniloc::ops {

namespace {

constexpr int64_t kMinConvRecomputeMacs = 64;

kernels::ConvGeometry conv_geometry(const Tensor& x, const Shape& weight, const Tensor& bias, const Conv2dOptions& o) {
  auto fail = [&](const std::string& why) {
    throw std::invalid_argument("conv2d: " + why + " (x " + shape_to_string(x.shape()) + ", weight " +
                                shape_to_string(weight) +
                                (bias.defined() ? ", bias " + shape_to_string(bias.shape()) : std::string()) + ")");
  };
  if (x.dim() != 4) fail("x must be [N, C, H, W]");
  if (static_cast<int64_t>(weight.size()) != 4) fail("weight must be [Cout, Cin/groups, Kh, Kw]");
  if (o.groups < 1) fail("groups must be >= 1");
  if (x.size(1) != weight[1] * o.groups) fail("x has " + std::to_string(x.size(1)) +
                                                  " channels but weight expects Cin/groups * groups = " +
                                                  std::to_string(weight[1] * o.groups));
  if (bias.defined() && (bias.dim() != 1 || bias.size(0) != weight[0])) fail("bias must be [Cout]");
  kernels::ConvGeometry g;
  g.batch = x.size(0);
  g.in_channels = x.size(1);
  g.in_h = x.size(2);
  g.in_w = x.size(3);
  g.out_channels = weight[0];
  g.kernel_h = weight[2];
  g.kernel_w = weight[3];
  g.stride_h = o.stride_h;
  g.stride_w = o.stride_w;
  g.pad_h = o.pad_h;
  g.pad_w = o.pad_w;
  g.dilation_h = o.dilation_h;
  g.dilation_w = o.dilation_w;
  g.groups = o.groups;
  g.validate();
  return g;
}

kernels::ConvGeometry conv_geometry(const Tensor& x, const Tensor& weight, const Tensor& bias,
                                    const Conv2dOptions& o) {
  return conv_geometry(x, weight.shape(), bias, o);
}

}  // namespace

Tensor conv2d(const Tensor& x_in, const Tensor& weight_in, const Tensor& bias_in, const Conv2dOptions& options) {
  const kernels::ConvGeometry g = conv_geometry(x_in, weight_in, bias_in, options);
  const Tensor x = x_in.contiguous(), weight = weight_in.contiguous();
  const Tensor bias = bias_in.defined() ? bias_in.contiguous() : Tensor();
  Tensor y = Tensor::empty({g.batch, g.out_channels, g.out_h(), g.out_w()});
  kernels::conv2d_forward(g, x.data(), weight.data(), bias.defined() ? bias.data() : nullptr, y.data());

  if (any_requires_grad({&x, &weight, &bias})) {
    // Kept: x's values only if grad_W needs them, the weight's only if grad_x does; the gradient slots.
    const GradTarget tx(x), tw(weight), tb(bias);
    // x as a recipe when it is recomputable (an activation of a BatchNorm's output): not kept at all.
    const SavedTensor x_values = tw.requires_grad() ? SavedTensor(x) : SavedTensor();
    const Tensor w_values = tx.requires_grad() ? weight.detach() : Tensor();
    record_op("conv2d", y, [x_values, w_values, tx, tw, tb, g](const Tensor& grad_out) {
      const Tensor gy = grad_out.contiguous();
      if (tx.requires_grad()) {
        Tensor gx = Tensor::empty(tx.shape());
        kernels::conv2d_backward_input(g, gy.data(), w_values.data(), gx.data());
        accumulate_grad_owned(tx, std::move(gx));
      }
      if (tw.requires_grad()) {
        Tensor gw = Tensor::empty(tw.shape());
        kernels::conv2d_backward_weight(g, x_values.values().data(), gy.data(), gw.data());
        accumulate_grad_owned(tw, std::move(gw));
      }
      if (tb.requires_grad()) {
        Tensor gb = Tensor::empty(tb.shape());
        kernels::conv2d_backward_bias(g, gy.data(), gb.data());
        accumulate_grad_owned(tb, std::move(gb));
      }
    });
    // y again from the kept (or recomputable) input when y is at least 4x bigger and cheap per element
    // (autograd.h): y's consumer (a BatchNorm, which keeps its input) then need not keep it. Shared: run once
    // per backward. Not below 64 multiply-adds per element: the GEMM's depth, far below its peak there.
    const int64_t macs = g.in_channels / g.groups * g.kernel_h * g.kernel_w;
    if (x_values.defined() && macs >= kMinConvRecomputeMacs && macs <= conv_recompute_max_macs() &&
        y.numel() >= 4 * x.numel()) {
      register_recompute(
          y, 1,
          [x_values, w = weight.detach(), b = bias.defined() ? bias.detach() : Tensor(), g](float* out) {
            const Tensor xv = x_values.values();
            kernels::conv2d_forward(g, xv.data(), w.data(), b.defined() ? b.data() : nullptr, out);
          },
          /*shared=*/true);
    }
  }
  return y;
}

kernels::PackedConvWeights pack_conv2d_weight(const Tensor& weight_in, const Conv2dOptions& o) {
  if (weight_in.dim() != 4 || o.groups < 1)
    throw std::invalid_argument("pack_conv2d_weight: weight must be [Cout, Cin/groups, Kh, Kw], got " +
                                shape_to_string(weight_in.shape()));
  const Tensor weight = weight_in.contiguous();
  // The packing needs only the kernel's geometry: any input the kernel fits in will do.
  const Tensor probe = Tensor::empty({1, weight.size(1) * o.groups, o.dilation_h * (weight.size(2) - 1) + 1,
                                      o.dilation_w * (weight.size(3) - 1) + 1});
  return kernels::pack_conv_weights(conv_geometry(probe, weight, Tensor(), o), weight.data());
}

Tensor conv2d_inference(const Tensor& x, const Tensor& weight, const kernels::PackedConvWeights& packed,
                        const Tensor& bias, const Conv2dOptions& options, bool relu, const Tensor& residual) {
  return conv2d_inference(x, weight, packed, bias, options,
                          relu ? kernels::ConvActivation::Relu : kernels::ConvActivation::None, residual);
}

Tensor conv2d_inference(const Tensor& x_in, const Tensor& weight_in, const kernels::PackedConvWeights& packed,
                        const Tensor& bias_in, const Conv2dOptions& options, kernels::ConvActivation activation,
                        const Tensor& residual_in) {
  if (any_requires_grad({&x_in, &weight_in, &bias_in, &residual_in}))
    throw std::logic_error("conv2d_inference: an input requires grad under grad mode; use conv2d");
  // A weight tensor whose storage was released (an inference-only model) still gives the shape.
  const bool plain = weight_in.defined() && weight_in.has_storage();
  if (!plain && !packed.holds_weights())
    throw std::invalid_argument("conv2d_inference: no weight data and no packed weights to run on");
  const Shape weight_shape = weight_in.defined() ? weight_in.shape()
                                                 : Shape{packed.out_channels, packed.in_per_group, packed.kernel_h,
                                                         packed.kernel_w};
  const kernels::ConvGeometry g = conv_geometry(x_in, weight_shape, bias_in, options);
  const Tensor x = x_in.contiguous();
  const Tensor weight = plain ? weight_in.contiguous() : Tensor();
  const Tensor bias = bias_in.defined() ? bias_in.contiguous() : Tensor();
  Tensor y = Tensor::empty({g.batch, g.out_channels, g.out_h(), g.out_w()});
  Tensor residual;
  if (residual_in.defined()) {
    if (residual_in.shape() != y.shape())
      throw std::invalid_argument("conv2d_inference: residual of shape " + shape_to_string(residual_in.shape()) +
                                  " for an output of shape " + shape_to_string(y.shape()));
    residual = residual_in.contiguous();
  }
  kernels::conv2d_forward_packed(g, x.data(), packed, weight.defined() ? weight.data() : nullptr, bias.defined() ? bias.data() : nullptr, y.data(),
                                 activation, residual.defined() ? residual.data() : nullptr);
  return y;
}

}  // namespace omniloc::ops
