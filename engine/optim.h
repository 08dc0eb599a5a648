// Stochastic gradient descent, exactly torch.optim.SGD's update (PyTorch 1.13, foreach=False), per parameter p
// with gradient g:
//   g = g + weight_decay * p                                   (if weight_decay != 0)
//   buf = g on the first step, else buf = momentum * buf + (1 - dampening) * g   (if momentum != 0)
//   g = nesterov ? g + momentum * buf : buf                    (if momentum != 0)
//   p = p - lr * g
// Parameters without a gradient are skipped (and get no momentum buffer), as in PyTorch.
//
//   Sgd sgd(model.parameters(), {.lr = 0.01f, .momentum = 0.9f});
//   for (...) { sgd.zero_grad(); ops::cross_entropy(model.forward(x), y).backward(); sgd.step(); }
//
// Checkpointing: momentum_buffers() (one per parameter, undefined until that parameter's first step) and
// step_count() are the whole state; write them out and assign them back to resume bit for bit.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/tensor.h"

namespace omniloc {

struct SgdOptions {
  float lr = 0.01f;
  float momentum = 0.0f;
  float dampening = 0.0f;
  float weight_decay = 0.0f;
  bool nesterov = false;
};

class Sgd {
 public:
  // Throws std::invalid_argument for a negative lr / momentum / weight decay, or nesterov without momentum or
  // with dampening (PyTorch's rules), or an undefined parameter.
  Sgd(std::vector<Tensor> parameters, const SgdOptions& options);

  void step();
  void zero_grad();  // drops every parameter's gradient

  float lr() const { return options_.lr; }
  void set_lr(float lr);  // for schedules
  const SgdOptions& options() const { return options_; }

  const std::vector<Tensor>& parameters() const { return parameters_; }
  std::vector<Tensor>& momentum_buffers() { return buffers_; }
  const std::vector<Tensor>& momentum_buffers() const { return buffers_; }
  int64_t step_count() const { return steps_; }
  void set_step_count(int64_t steps) { steps_ = steps; }

 private:
  std::vector<Tensor> parameters_;
  std::vector<Tensor> buffers_;
  SgdOptions options_;
  int64_t steps_ = 0;
};

}  // namespace omniloc
