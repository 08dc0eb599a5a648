// Reverse-mode autograd as a tape.
//
// Every differentiable op computes its output, then (when grad mode is on and an input requires grad) calls
// record_op() with a closure that knows how to turn d loss / d output into d loss / d inputs. backward(root)
// seeds d root / d root = 1 and runs the tape from the newest entry to the oldest; each closure adds into its
// inputs' gradients with accumulate_grad(). Gradients always accumulate (+=) into .grad(); the optimiser's
// zero_grad() clears them. The tape is per thread and is emptied by backward().
//
// Inference runs under NoGradGuard: nothing is recorded and nothing is kept alive for a backward pass.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "engine/tensor.h"

namespace omniloc {

using BackwardFn = std::function<void(const Tensor& grad_output)>;

bool grad_mode_enabled();

class NoGradGuard {
 public:
  NoGradGuard();
  ~NoGradGuard();
  NoGradGuard(const NoGradGuard&) = delete;
  NoGradGuard& operator=(const NoGradGuard&) = delete;

 private:
  bool previous_;
};

// True when an op over these inputs must be recorded: grad mode is on and one of them requires grad.
bool any_requires_grad(std::initializer_list<const Tensor*> inputs);
bool any_requires_grad(const std::vector<Tensor>& inputs);

// Marks `output` as requiring grad and appends the op to the tape. `inputs` are kept alive until backward.
void record_op(const char* name, std::vector<Tensor> inputs, const Tensor& output, BackwardFn backward);

// t.grad += g, allocating t.grad on first use. Does nothing when t is undefined or does not require grad.
// g must have t's shape.
void accumulate_grad(const Tensor& t, const Tensor& g);

// accumulate_grad for a gradient the caller has just computed and gives up (std::move): on t's first gradient
// g's buffer becomes t.grad with no copy. Falls back to the copy when g is a view (its storage is shared).
// The caller must hold no other handle to g: t.grad is later updated in place.
void accumulate_grad_owned(const Tensor& t, Tensor&& g);

// Runs the tape backwards from `root`. With no `grad_root`, root must hold one element and is seeded with 1.
void backward(const Tensor& root, const Tensor& grad_root = Tensor());

// Forgets every recorded op without running it (after a forward pass whose loss is not needed).
void clear_tape();
size_t tape_size();

// Per-op timing of backward(), for `omniloc bench train --profile`: while a sink is set (on this thread),
// backward() appends one record per tape entry it runs: the op's name, its output's shape and the wall seconds
// its closure took. Off (nullptr) by default: then backward() reads no clock.
struct BackwardOpRecord {
  const char* name = "";
  Shape output_shape;
  double seconds = 0;
};
void set_backward_profile(std::vector<BackwardOpRecord>* sink);

}  // namespace omniloc
