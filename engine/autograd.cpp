#include "engine/autograd.h"

#include <chrono>
#include <stdexcept>
#include <unordered_set>

namespace omniloc {

namespace {

struct TapeEntry {
  const char* name;
  std::vector<Tensor> inputs;
  Tensor output;
  BackwardFn backward;
};

thread_local bool t_grad_enabled = true;
thread_local std::vector<TapeEntry> t_tape;
thread_local std::vector<BackwardOpRecord>* t_profile = nullptr;

}  // namespace

bool grad_mode_enabled() { return t_grad_enabled; }

NoGradGuard::NoGradGuard() : previous_(t_grad_enabled) { t_grad_enabled = false; }
NoGradGuard::~NoGradGuard() { t_grad_enabled = previous_; }

bool any_requires_grad(std::initializer_list<const Tensor*> inputs) {
  if (!t_grad_enabled) return false;
  for (const Tensor* t : inputs)
    if (t && t->defined() && t->requires_grad()) return true;
  return false;
}

bool any_requires_grad(const std::vector<Tensor>& inputs) {
  if (!t_grad_enabled) return false;
  for (const Tensor& t : inputs)
    if (t.defined() && t.requires_grad()) return true;
  return false;
}

void record_op(const char* name, std::vector<Tensor> inputs, const Tensor& output, BackwardFn backward) {
  if (!t_grad_enabled) return;
  Tensor out = output;
  out.set_requires_grad(true);
  t_tape.push_back(TapeEntry{name, std::move(inputs), out, std::move(backward)});
}

void accumulate_grad(const Tensor& t, const Tensor& g) {
  if (!t.defined() || !t.requires_grad() || !g.defined()) return;
  if (t.shape() != g.shape())
    throw std::logic_error("accumulate_grad: gradient shape " + shape_to_string(g.shape()) + " for tensor " +
                           shape_to_string(t.shape()));
  Tensor current = t.grad();
  if (!current.defined()) {
    Tensor copy = g.is_contiguous() ? g.clone() : g.contiguous().clone();
    const_cast<Tensor&>(t).set_grad(copy);
    return;
  }
  const Tensor src = g.is_contiguous() ? g : g.clone();
  float* dst = current.data();
  const float* s = src.data();
  const int64_t n = current.numel();
  for (int64_t i = 0; i < n; ++i) dst[i] += s[i];
}

void accumulate_grad_owned(const Tensor& t, Tensor&& g) {
  if (!t.defined() || !t.requires_grad() || !g.defined()) return;
  const bool sole_owner = g.has_storage() && g.storage().use_count() == 1 && g.is_contiguous() && g.offset() == 0 &&
                          !g.requires_grad();
  if (t.grad().defined() || !sole_owner || t.shape() != g.shape()) {
    accumulate_grad(t, g);
    return;
  }
  const_cast<Tensor&>(t).set_grad(g);
  g = Tensor();
}

void backward(const Tensor& root, const Tensor& grad_root) {
  if (!root.defined()) throw std::invalid_argument("backward: undefined root tensor");
  if (!root.requires_grad())
    throw std::invalid_argument("backward: the root does not require grad (was it computed under NoGradGuard?)");
  Tensor seed = grad_root;
  if (!seed.defined()) {
    if (root.numel() != 1)
      throw std::invalid_argument("backward: root of shape " + shape_to_string(root.shape()) +
                                  " needs an explicit gradient");
    seed = Tensor::ones(root.shape());
  }
  // Take the tape so that ops recorded by closures (none today) cannot invalidate our iteration.
  std::vector<TapeEntry> tape = std::move(t_tape);
  t_tape.clear();
  NoGradGuard no_grad;
  accumulate_grad(root, seed);
  for (size_t i = tape.size(); i-- > 0;) {
    TapeEntry& e = tape[i];
    const Tensor g = e.output.grad();
    if (g.defined()) {
      if (t_profile) {
        const auto t0 = std::chrono::steady_clock::now();
        e.backward(g);
        const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        t_profile->push_back(BackwardOpRecord{e.name, e.output.shape(), s});
      } else {
        e.backward(g);
      }
    }
    // Like PyTorch, non-leaf tensors do not keep their gradient: freeing it here bounds backward's memory.
    e.output.impl()->grad = Tensor();
    e = TapeEntry{};
  }
}

void clear_tape() { t_tape.clear(); }
void set_backward_profile(std::vector<BackwardOpRecord>* sink) { t_profile = sink; }
size_t tape_size() { return t_tape.size(); }

}  // namespace omniloc
