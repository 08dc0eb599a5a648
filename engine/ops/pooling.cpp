// max_pool2d and adaptive_avg_pool2d: forward and backward over engine/kernels/pool.h. x [N, C, H, W].
// Inference (no gradient wanted) takes the fast paths of engine/kernels/pool_fast.h: max-pool without the argmax
// the backward needs (identical output), and the global 1x1 average with a vectorised sum.
#include <stdexcept>
#include <string>
#include <vector>
#include <memory>

#include "engine/autograd.h"
#include "engine/kernels/pool.h"
#include "engine/kernels/pool_fast.h"
#include "engine/ops.h"

namespace omniloc::ops {

// ---- max_pool2d ---------------------------------------------------------------------------------------------

Tensor max_pool2d(const Tensor& x_in, const MaxPool2dOptions& o) {
  auto fail = [&](const std::string& why) {
    throw std::invalid_argument("max_pool2d: " + why + " (x " + shape_to_string(x_in.shape()) + ", kernel " +
                                std::to_string(o.kernel_h) + "x" + std::to_string(o.kernel_w) + ", stride " +
                                std::to_string(o.stride_h) + "x" + std::to_string(o.stride_w) + ", pad " +
                                std::to_string(o.pad_h) + "x" + std::to_string(o.pad_w) + ")");
  };
  if (x_in.dim() != 4) fail("x must be [N, C, H, W]");
  if (o.kernel_h < 1 || o.kernel_w < 1 || o.stride_h < 1 || o.stride_w < 1) fail("kernel and stride must be >= 1");
  if (o.pad_h < 0 || o.pad_w < 0 || o.pad_h > o.kernel_h / 2 || o.pad_w > o.kernel_w / 2)
    fail("padding must be between 0 and half the kernel (as PyTorch requires)");
  kernels::PoolGeometry g;
  g.planes = x_in.size(0) * x_in.size(1);
  g.in_h = x_in.size(2);
  g.in_w = x_in.size(3);
  g.kernel_h = o.kernel_h, g.kernel_w = o.kernel_w, g.stride_h = o.stride_h, g.stride_w = o.stride_w;
  g.pad_h = o.pad_h, g.pad_w = o.pad_w;
  if (g.in_h + 2 * g.pad_h < g.kernel_h || g.in_w + 2 * g.pad_w < g.kernel_w) fail("kernel larger than padded input");
  g.out_h = kernels::pool_output_size(g.in_h, g.kernel_h, g.stride_h, g.pad_h, o.ceil_mode);
  g.out_w = kernels::pool_output_size(g.in_w, g.kernel_w, g.stride_w, g.pad_w, o.ceil_mode);
  if (g.in_h * g.in_w > INT32_MAX) fail("planes larger than 2^31 elements");
  const Tensor x = x_in.contiguous();
  Tensor y = Tensor::empty({x.size(0), x.size(1), g.out_h, g.out_w});
  if (!any_requires_grad({&x})) {
    kernels::max_pool2d_forward_fast(g, x.data(), y.data());
    return y;
  }
  auto argmax = std::make_shared<std::vector<int32_t>>(static_cast<size_t>(y.numel()));
  kernels::max_pool2d_forward_argmax_fast(g, x.data(), y.data(), argmax->data());
  // The argmax indices and x's slot: the backward reads no values of x.
  record_op("max_pool2d", y, [tx = GradTarget(x), g, argmax](const Tensor& grad_out) {
    const Tensor gy = grad_out.contiguous();
    Tensor gx = Tensor::empty(tx.shape());
    kernels::max_pool2d_backward<float>(g, gy.data(), argmax->data(), gx.data());
    accumulate_grad_owned(tx, std::move(gx));
  });
  return y;
}

// ---- adaptive_avg_pool2d ------------------------------------------------------------------------------------

Tensor adaptive_avg_pool2d(const Tensor& x_in, int64_t out_h, int64_t out_w) {
  if (x_in.dim() != 4 || out_h < 1 || out_w < 1)
    throw std::invalid_argument("adaptive_avg_pool2d: needs x [N, C, H, W] and an output size >= 1, got x " +
                                shape_to_string(x_in.shape()) + " -> " + std::to_string(out_h) + "x" +
                                std::to_string(out_w));
  kernels::PoolGeometry g;
  g.planes = x_in.size(0) * x_in.size(1);
  g.in_h = x_in.size(2);
  g.in_w = x_in.size(3);
  g.out_h = out_h;
  g.out_w = out_w;
  if (g.in_h < 1 || g.in_w < 1)
    throw std::invalid_argument("adaptive_avg_pool2d: empty input plane " + shape_to_string(x_in.shape()));
  const Tensor x = x_in.contiguous();
  Tensor y = Tensor::empty({x.size(0), x.size(1), out_h, out_w});
  if (out_h == 1 && out_w == 1) kernels::global_avg_pool2d_fast(g, x.data(), y.data());
  else kernels::adaptive_avg_pool2d_forward<float>(g, x.data(), y.data());
  if (any_requires_grad({&x})) {
    record_op("adaptive_avg_pool2d", y, [tx = GradTarget(x), g](const Tensor& grad_out) {
      const Tensor gy = grad_out.contiguous();
      Tensor gx = Tensor::empty(tx.shape());
      kernels::adaptive_avg_pool2d_backward<float>(g, gy.data(), gx.data());
      accumulate_grad_owned(tx, std::move(gx));
    });
  }
  return y;
}

}  // namespace omniloc::ops
