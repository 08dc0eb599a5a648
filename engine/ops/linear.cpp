// linear (nn.Linear: y = x W^T + b over the last dimension) and matmul, forward and backward, through sgemm's
// transpose flags so no operand is ever copied to transpose it.
#include <stdexcept>
#include <string>

#include "engine/autograd.h"
#include "engine/kernels/gemm.h"
#include "engine/ops.h"

namespace omniloc::ops {

// ---- linear: x [..., in] (M rows), W [out, in], b [out] -> y [..., out] -------------------------------------

Tensor linear(const Tensor& x_in, const Tensor& weight_in, const Tensor& bias_in) {
  auto fail = [&](const std::string& why) {
    throw std::invalid_argument("linear: " + why + " (x " + shape_to_string(x_in.shape()) + ", weight " +
                                shape_to_string(weight_in.shape()) +
                                (bias_in.defined() ? ", bias " + shape_to_string(bias_in.shape()) : std::string()) +
                                ")");
  };
  if (x_in.dim() < 1) fail("x must have at least one dimension");
  if (weight_in.dim() != 2) fail("weight must be [out, in]");
  const int64_t in = weight_in.size(1), out = weight_in.size(0);
  if (x_in.size(-1) != in) fail("x's last dimension must equal weight's in");
  if (bias_in.defined() && (bias_in.dim() != 1 || bias_in.size(0) != out)) fail("bias must be [out]");
  const Tensor x = x_in.contiguous(), weight = weight_in.contiguous();
  const Tensor bias = bias_in.defined() ? bias_in.contiguous() : Tensor();
  const int64_t m = in == 0 ? 0 : x.numel() / in;
  Shape out_shape = x.shape();
  out_shape.back() = out;
  Tensor y = Tensor::empty(out_shape);
  float* yp = y.data();
  if (bias.defined()) {
    for (int64_t i = 0; i < m; ++i)
      for (int64_t j = 0; j < out; ++j) yp[i * out + j] = bias.data()[j];
  }
  if (in == 0) {
    if (!bias.defined()) y.fill_(0.0f);
  } else {
    // y [M, out] (+)= x [M, in] x W^T   (W stored [out, in]: op(B) = B^T with ldb = in)
    kernels::sgemm(kernels::GemmShape{m, out, in, false, true, in, in, out}, 1.0f, x.data(), weight.data(),
                   bias.defined() ? 1.0f : 0.0f, yp);
  }

  if (any_requires_grad({&x, &weight, &bias})) {
    // x's values only for grad_W, the weight's only for grad_x; the bias needs its slot only.
    const GradTarget tx(x), tw(weight), tb(bias);
    const SavedTensor x_values = tw.requires_grad() ? SavedTensor(x) : SavedTensor();
    const Tensor w_values = tx.requires_grad() ? weight.detach() : Tensor();
    record_op("linear", y, [x_values, w_values, tx, tw, tb, m, in, out](const Tensor& grad_out) {
      const Tensor gy = grad_out.contiguous();
      if (tx.requires_grad()) {
        // grad_x [M, in] = grad_y [M, out] x W [out, in]
        Tensor gx = Tensor::zeros(tx.shape());
        if (in > 0) kernels::sgemm(kernels::GemmShape{m, in, out, false, false, out, in, in}, 1.0f, gy.data(),
                                   w_values.data(), 0.0f, gx.data());
        accumulate_grad_owned(tx, std::move(gx));
      }
      if (tw.requires_grad()) {
        // grad_W [out, in] = grad_y^T [out, M] x x [M, in]   (grad_y stored [M, out]: lda = out)
        Tensor gw = Tensor::zeros(tw.shape());
        if (in > 0) kernels::sgemm(kernels::GemmShape{out, in, m, true, false, out, in, in}, 1.0f, gy.data(),
                                   x_values.values().data(), 0.0f, gw.data());
        accumulate_grad_owned(tw, std::move(gw));
      }
      if (tb.requires_grad()) {
        Tensor gb = Tensor::zeros({out});
        float* b = gb.data();
        const float* g = gy.data();
        for (int64_t i = 0; i < m; ++i)
          for (int64_t j = 0; j < out; ++j) b[j] += g[i * out + j];
        accumulate_grad_owned(tb, std::move(gb));
      }
    });
  }
  return y;
}

// ---- matmul: a [M, K] x b [K, N] -> [M, N] ------------------------------------------------------------------

Tensor matmul(const Tensor& a_in, const Tensor& b_in) {
  if (a_in.dim() != 2 || b_in.dim() != 2 || a_in.size(1) != b_in.size(0))
    throw std::invalid_argument("matmul: needs a [M, K] and b [K, N], got " + shape_to_string(a_in.shape()) +
                                " and " + shape_to_string(b_in.shape()));
  const Tensor a = a_in.contiguous(), b = b_in.contiguous();
  const int64_t m = a.size(0), k = a.size(1), n = b.size(1);
  Tensor y = Tensor::zeros({m, n});
  if (k > 0) kernels::sgemm(kernels::GemmShape{m, n, k, false, false, k, n, n}, 1.0f, a.data(), b.data(), 0.0f,
                            y.data());
  if (any_requires_grad({&a, &b})) {
    record_op("matmul", {a, b}, y, [a, b, m, k, n](const Tensor& grad_out) {
      const Tensor gy = grad_out.contiguous();
      if (a.requires_grad()) {
        // grad_a [M, K] = grad_y [M, N] x b^T   (b stored [K, N]: ldb = N)
        Tensor ga = Tensor::zeros({m, k});
        if (n > 0) kernels::sgemm(kernels::GemmShape{m, k, n, false, true, n, n, k}, 1.0f, gy.data(), b.data(), 0.0f,
                                  ga.data());
        accumulate_grad_owned(a, std::move(ga));
      }
      if (b.requires_grad()) {
        // grad_b [K, N] = a^T x grad_y   (a stored [M, K]: lda = K)
        Tensor gb = Tensor::zeros({k, n});
        if (m > 0) kernels::sgemm(kernels::GemmShape{k, n, m, true, false, k, n, n}, 1.0f, a.data(), gy.data(), 0.0f,
                                  gb.data());
        accumulate_grad_owned(b, std::move(gb));
      }
    });
  }
  return y;
}

}  // namespace omniloc::ops
