#include "engine/optim.h"

#include <stdexcept>
#include <string>

namespace omniloc {

Sgd::Sgd(std::vector<Tensor> parameters, const SgdOptions& options)
    : parameters_(std::move(parameters)), buffers_(parameters_.size()), options_(options) {
  if (!(options.lr >= 0.0f)) throw std::invalid_argument("Sgd: invalid learning rate " + std::to_string(options.lr));
  if (!(options.momentum >= 0.0f)) throw std::invalid_argument("Sgd: invalid momentum " + std::to_string(options.momentum));
  if (!(options.weight_decay >= 0.0f))
    throw std::invalid_argument("Sgd: invalid weight_decay " + std::to_string(options.weight_decay));
  if (options.nesterov && (options.momentum <= 0.0f || options.dampening != 0.0f))
    throw std::invalid_argument("Sgd: nesterov momentum requires a momentum and zero dampening");
  for (size_t i = 0; i < parameters_.size(); ++i)
    if (!parameters_[i].defined() || !parameters_[i].is_contiguous())
      throw std::invalid_argument("Sgd: parameter " + std::to_string(i) + " is undefined or not contiguous");
}

void Sgd::set_lr(float lr) {
  if (!(lr >= 0.0f)) throw std::invalid_argument("Sgd::set_lr: invalid learning rate " + std::to_string(lr));
  options_.lr = lr;
}

void Sgd::zero_grad() {
  for (Tensor& p : parameters_) p.zero_grad();
}

void Sgd::step() {
  const float lr = options_.lr, momentum = options_.momentum, wd = options_.weight_decay;
  const float damp = 1.0f - options_.dampening;
  for (size_t k = 0; k < parameters_.size(); ++k) {
    Tensor& p = parameters_[k];
    const Tensor grad = p.grad();
    if (!grad.defined()) continue;
    check_same_shape(p, grad, "Sgd::step (parameter vs gradient)");
    const Tensor g_in = grad.contiguous();
    const float* g = g_in.data();
    float* w = p.data();
    const int64_t n = p.numel();
    if (momentum == 0.0f) {
      for (int64_t i = 0; i < n; ++i) {
        const float d = wd != 0.0f ? g[i] + wd * w[i] : g[i];
        w[i] -= lr * d;
      }
      continue;
    }
    Tensor& buf = buffers_[k];
    const bool first = !buf.defined();
    if (first) buf = Tensor::empty(p.shape());
    check_same_shape(p, buf, "Sgd::step (parameter vs momentum buffer)");
    float* b = buf.data();
    for (int64_t i = 0; i < n; ++i) {
      const float d = wd != 0.0f ? g[i] + wd * w[i] : g[i];
      b[i] = first ? d : momentum * b[i] + damp * d;
      const float update = options_.nesterov ? d + momentum * b[i] : b[i];
      w[i] -= lr * update;
    }
  }
  ++steps_;
}

}  // namespace omniloc
