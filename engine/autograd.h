// Reverse-mode autograd as a tape.
//
// Every differentiable op computes its output, then (when grad mode is on and an input requires grad) calls
// record_op() with a closure that knows how to turn d loss / d output into d loss / d inputs. backward(root)
// seeds d root / d root = 1 and runs the tape from the newest entry to the oldest; each closure adds into its
// inputs' gradients with accumulate_grad(). Gradients always accumulate (+=) into .grad(); the optimiser's
// zero_grad() clears them. The tape is per thread and is emptied by backward().
//
// Memory: the tape keeps no tensor's data. An entry holds its output's gradient slot (GradTarget) and the
// closure; the closure holds what its backward reads (a Tensor: its buffer) and, for an input whose values it
// does not read, only that input's GradTarget. So a forward intermediate dies as soon as neither the caller nor
// a backward needs its values; a tensor saved by two ops is one buffer; each closure (and what it saved) is
// destroyed right after it ran, and each non-leaf gradient right after its producer's backward used it.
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

// The route to one tensor's gradient without its data: its AutogradSlot and shape. Empty (requires_grad()
// false) when the tensor is undefined or does not require grad at the time it is made. An op's backward holds
// this for an input whose values it does not need (add's operands, reshape's input, the input of relu, whose
// backward reads the output), so the input's buffer can be freed during the forward.
class GradTarget {
 public:
  GradTarget() = default;
  GradTarget(const Tensor& t);  // NOLINT: implicit, so accumulate_grad(x, g) reads the same for both
  bool requires_grad() const { return slot_ != nullptr; }
  const Shape& shape() const { return shape_; }
  int64_t numel() const { return shape_numel(shape_); }
  Tensor grad() const;                         // undefined if none yet
  void set_grad(const Tensor& g) const;        // no-op when empty
  bool same_slot(const GradTarget& o) const { return slot_ == o.slot_; }

 private:
  std::shared_ptr<AutogradSlot> slot_;
  Shape shape_;
};

// A tensor an op's backward reads, kept as its buffer or, when a cheap element-wise op produced it from tensors
// that are kept anyway, as the recipe that recomputes it (rematerialisation). BatchNorm's output (an affine map
// of its saved input), an activation of that, an SE gate times that, a residual sum: a backward that needs one
// of those recomputes it in one to a few element-wise passes instead of the forward keeping one more buffer the
// size of an activation alive until the backward. values() recomputes bit for bit what the forward computed
// (the same kernels on the same inputs).
struct Recompute;
class SavedTensor {
 public:
  SavedTensor() = default;
  // Looks t up among the outputs registered with register_recompute (during this forward); keeps t's buffer
  // when t has no recipe or its recipe would cost more than kMaxRecomputeDepth passes.
  explicit SavedTensor(const Tensor& t);
  // Keeps t's buffer (no recipe), for a caller that knows it is kept anyway.
  static SavedTensor keep(const Tensor& t);
  bool defined() const { return kept_.defined() || recompute_ != nullptr; }
  bool recomputed() const { return recompute_ != nullptr; }
  const Shape& shape() const;
  int64_t numel() const { return shape_numel(shape()); }
  // Element-wise passes values() costs (0 when kept).
  int depth() const;
  // The values: the kept buffer, or a fresh contiguous buffer the recipe fills.
  Tensor values() const;

 private:
  Tensor kept_;
  std::shared_ptr<const Recompute> recompute_;
};

// The most element-wise passes a SavedTensor recomputes (longer recipes keep the buffer instead: a ResNet's
// residual sums would otherwise chain through every block of a stage).
constexpr int kMaxRecomputeDepth = 4;

// Recomputation on (the default) or off (then every SavedTensor keeps its buffer: what the step costs without
// it, and tests that compare the two). OMNILOC_RECOMPUTE=0 in the environment turns it off at start.
void set_saved_tensor_recompute(bool on);
bool saved_tensor_recompute();

// Declares that `output` (a fresh contiguous buffer) can be refilled by `fill(float* out)`, which costs `depth`
// element-wise passes over the inputs it captured (SavedTensors). Only while grad mode is on; the registry is
// emptied when backward() or clear_tape() runs.
//
// With `shared`, the first values() call of any SavedTensor holding this recipe fills one buffer that every
// other holder then reads, until the last holder is gone: for a recipe too costly to run once per reader (a
// convolution), which then counts as `depth` passes however deep its own inputs' recipes are.
void register_recompute(const Tensor& output, int depth, std::function<void(float*)> fill, bool shared = false);

// Convolutions whose outputs are recomputed instead of kept: those costing at most this many multiply-adds per
// output element (input channels per group x kernel height x kernel width), when their input is kept or
// recomputable anyway (it is whenever the weight wants a gradient). A ResNet bottleneck's last 1x1 convolution
// in the first two stages (64 or 128 inputs, 4x as many outputs) is the case it is for: the biggest buffer of
// the block for 2 x 64-128 flops per element. 0 turns it off; OMNILOC_RECOMPUTE_CONV_MACS sets it at start.
constexpr int kDefaultConvRecomputeMaxMacs = 128;
void set_conv_recompute_max_macs(int macs);
int conv_recompute_max_macs();

// Marks `output` as requiring grad and appends the op to the tape: its output's GradTarget and the closure.
// The closure must capture what its backward reads; nothing else is kept.
void record_op(const char* name, const Tensor& output, BackwardFn backward);
// The older form: `inputs` are no longer kept (the closure keeps what it needs); same as the one above.
void record_op(const char* name, std::vector<Tensor> inputs, const Tensor& output, BackwardFn backward);

// t.grad += g, allocating t.grad on first use. Does nothing when t is empty (undefined or not requiring grad).
// g must have t's shape. The sum goes into t.grad's buffer when t.grad alone holds it, else into a new one.
void accumulate_grad(const GradTarget& t, const Tensor& g);
void accumulate_grad(const Tensor& t, const Tensor& g);

// accumulate_grad for a gradient the caller has just computed and gives up (std::move): on t's first gradient
// g's buffer becomes t.grad with no copy. Falls back to the copy when g is a view (its storage is shared).
// The caller must hold no other handle to g: t.grad is later updated in place.
void accumulate_grad_owned(const GradTarget& t, Tensor&& g);
void accumulate_grad_owned(const Tensor& t, Tensor&& g);

// accumulate_grad for an op that passes its output's gradient on unchanged (add, to both operands): on t's first
// gradient t.grad shares g's buffer, no copy. While another tensor still sees that buffer (the output's gradient
// until the tape drops it right after the closure, the other operand's), a later accumulate_grad into t writes
// its sum to a new buffer, so no one else's gradient changes (an op on x + x: t.grad = g + g, still right).
void accumulate_grad_passed_on(const GradTarget& t, const Tensor& g);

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
