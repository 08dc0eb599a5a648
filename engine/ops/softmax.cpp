// Classification ops over the last dimension: softmax, log_softmax and the cross-entropy loss
// (torch.nn.CrossEntropyLoss with mean reduction). The math is in engine/kernels/softmax_reference.h; rows run
// in parallel, sums accumulate in double.
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/autograd.h"
#include "engine/kernels/softmax_reference.h"
#include "engine/ops.h"
#include "engine/threading.h"

namespace omniloc::ops {

namespace {

enum class RowOp { Softmax, LogSoftmax };

Tensor row_op(RowOp op, const Tensor& x_in) {
  const char* name = op == RowOp::Softmax ? "softmax" : "log_softmax";
  if (x_in.dim() < 1 || x_in.size(-1) == 0)
    throw std::invalid_argument(std::string(name) + ": expected [..., C] with C > 0, got " +
                                shape_to_string(x_in.shape()));
  const Tensor x = x_in.contiguous();
  const int64_t n = x.size(-1), rows = x.numel() / n;
  Tensor y = Tensor::empty(x.shape());
  const float* px = x.data();
  float* py = y.data();
  // ---- forward
#pragma omp parallel for schedule(static) num_threads(num_threads()) if (x.numel() > (1 << 15))
  for (int64_t r = 0; r < rows; ++r) {
    if (op == RowOp::Softmax) kernels::softmax_row<float, double>(px + r * n, n, py + r * n);
    else kernels::log_softmax_row<float, double>(px + r * n, n, py + r * n);
  }
  // ---- backward (from the saved output y)
  if (any_requires_grad({&x})) {
    const Tensor saved = y.detach();
    record_op(name, y, [tx = GradTarget(x), saved, op, n, rows](const Tensor& g) {
      const Tensor gy = g.contiguous();
      Tensor gx = Tensor::empty(tx.shape());
      const float* ps = saved.data();
      const float* pg = gy.data();
      float* pgx = gx.data();
#pragma omp parallel for schedule(static) num_threads(num_threads()) if (tx.numel() > (1 << 15))
      for (int64_t r = 0; r < rows; ++r) {
        if (op == RowOp::Softmax) kernels::softmax_row_backward<float, double>(ps + r * n, pg + r * n, n, pgx + r * n);
        else kernels::log_softmax_row_backward<float, double>(ps + r * n, pg + r * n, n, pgx + r * n);
      }
      accumulate_grad_owned(tx, std::move(gx));
    });
  }
  return y;
}

}  // namespace

Tensor softmax(const Tensor& x) { return row_op(RowOp::Softmax, x); }
Tensor log_softmax(const Tensor& x) { return row_op(RowOp::LogSoftmax, x); }

// ---- cross_entropy: loss = mean_r (log sum_i exp x[r, i] - x[r, t_r]);  gx = g (softmax(x) - onehot(t)) / N --

Tensor cross_entropy(const Tensor& logits_in, const std::vector<int64_t>& targets) {
  if (logits_in.dim() != 2)
    throw std::invalid_argument("cross_entropy: logits must be [N, C], got " + shape_to_string(logits_in.shape()));
  const int64_t rows = logits_in.size(0), n = logits_in.size(1);
  if (static_cast<int64_t>(targets.size()) != rows)
    throw std::invalid_argument("cross_entropy: " + std::to_string(targets.size()) + " targets for logits " +
                                shape_to_string(logits_in.shape()));
  if (rows == 0 || n == 0)
    throw std::invalid_argument("cross_entropy: empty logits " + shape_to_string(logits_in.shape()));
  for (int64_t r = 0; r < rows; ++r)
    if (targets[r] < 0 || targets[r] >= n)
      throw std::invalid_argument("cross_entropy: target " + std::to_string(targets[r]) + " of sample " +
                                  std::to_string(r) + " is out of range [0, " + std::to_string(n) + ")");
  const Tensor logits = logits_in.contiguous();
  auto prob = std::make_shared<std::vector<float>>(static_cast<size_t>(rows * n));
  const double loss =
      kernels::cross_entropy_reference<float, double>(logits.data(), targets.data(), rows, n, prob->data());
  Tensor y = Tensor::full({}, static_cast<float>(loss));
  if (any_requires_grad({&logits})) {
    record_op("cross_entropy", y, [tl = GradTarget(logits), prob, targets, rows, n](const Tensor& g) {
      Tensor gx = Tensor::empty(tl.shape());
      kernels::cross_entropy_backward_reference<float>(prob->data(), targets.data(), rows, n, g.item(), gx.data());
      accumulate_grad_owned(tl, std::move(gx));
    });
  }
  return y;
}

}  // namespace omniloc::ops
