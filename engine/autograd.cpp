#include "engine/autograd.h"

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <stdexcept>
#include <unordered_map>

#include "engine/kernels/pointwise.h"

namespace omniloc {

// The buffer a shared recipe fills once for all its holders (every copy of the Recompute points to it).
struct RecomputeMemo {
  Shape shape;
  Tensor value;
};

struct Recompute {
  Shape shape;
  int depth = 1;
  std::function<void(float*)> fill;
  std::shared_ptr<RecomputeMemo> memo;  // set for a shared recipe
};

namespace {

struct TapeEntry {
  const char* name;
  GradTarget output;  // the slot the consumers' backwards fill: not the output's data
  BackwardFn backward;
};

// The recomputable outputs of this forward, by storage; the weak pointer tells a live storage from a new one
// that got a freed one's address.
struct RecomputeEntry {
  std::weak_ptr<Storage> storage;
  std::shared_ptr<const Recompute> recipe;
};
thread_local std::unordered_map<const Storage*, RecomputeEntry> t_recompute;

bool recompute_from_environment() {
  const char* v = std::getenv("OMNILOC_RECOMPUTE");
  return !(v && std::string(v) == "0");
}
std::atomic<bool> g_recompute{recompute_from_environment()};

int conv_macs_from_environment() {
  const char* v = std::getenv("OMNILOC_RECOMPUTE_CONV_MACS");
  return v && *v ? std::atoi(v) : kDefaultConvRecomputeMaxMacs;
}
std::atomic<int> g_conv_recompute_macs{conv_macs_from_environment()};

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

GradTarget::GradTarget(const Tensor& t) {
  if (!t.defined() || !t.requires_grad()) return;
  slot_ = t.impl()->autograd_slot();
  shape_ = t.shape();
}

Tensor GradTarget::grad() const { return slot_ ? slot_->grad : Tensor(); }

void GradTarget::set_grad(const Tensor& g) const {
  if (slot_) slot_->grad = g;
}

SavedTensor::SavedTensor(const Tensor& t) {
  if (!t.defined()) return;
  if (t.has_storage() && t.is_contiguous() && t.offset() == 0 && !t_recompute.empty() && g_recompute.load()) {
    const auto it = t_recompute.find(t.storage().get());
    if (it != t_recompute.end()) {
      const std::shared_ptr<Storage> live = it->second.storage.lock();
      if (live == t.storage() && it->second.recipe->depth <= kMaxRecomputeDepth &&
          shape_numel(it->second.recipe->shape) == t.numel()) {
        auto r = std::make_shared<Recompute>(*it->second.recipe);
        r->shape = t.shape();  // a view (reshape, flatten) of the registered buffer: same values, its shape
        recompute_ = std::move(r);
        return;
      }
    }
  }
  kept_ = t.detach();
}

SavedTensor SavedTensor::keep(const Tensor& t) {
  SavedTensor s;
  if (t.defined()) s.kept_ = t.detach();
  return s;
}

const Shape& SavedTensor::shape() const {
  static const Shape kNone{};
  if (recompute_) return recompute_->shape;
  return kept_.defined() ? kept_.shape() : kNone;
}

int SavedTensor::depth() const { return recompute_ ? recompute_->depth : 0; }

Tensor SavedTensor::values() const {
  if (!recompute_) return kept_;
  if (RecomputeMemo* m = recompute_->memo.get()) {
    if (!m->value.defined()) {
      Tensor v = Tensor::empty(m->shape);
      recompute_->fill(v.data());
      m->value = std::move(v);
    }
    return m->value.view(recompute_->shape);
  }
  Tensor out = Tensor::empty(recompute_->shape);
  recompute_->fill(out.data());
  return out;
}

void set_conv_recompute_max_macs(int macs) { g_conv_recompute_macs.store(macs); }
int conv_recompute_max_macs() { return g_recompute.load() ? g_conv_recompute_macs.load() : 0; }

void register_recompute(const Tensor& output, int depth, std::function<void(float*)> fill, bool shared) {
  if (!t_grad_enabled || !g_recompute.load() || !output.defined() || !output.has_storage() || !output.is_contiguous() ||
      output.offset() != 0 || depth > kMaxRecomputeDepth)
    return;
  auto r = std::make_shared<Recompute>();
  r->shape = output.shape();
  r->depth = depth;
  r->fill = std::move(fill);
  if (shared) {
    r->memo = std::make_shared<RecomputeMemo>();
    r->memo->shape = output.shape();
  }
  t_recompute[output.storage().get()] = RecomputeEntry{output.storage(), std::move(r)};
}

void set_saved_tensor_recompute(bool on) { g_recompute.store(on); }
bool saved_tensor_recompute() { return g_recompute.load(); }

void record_op(const char* name, const Tensor& output, BackwardFn backward) {
  if (!t_grad_enabled) return;
  Tensor out = output;
  out.set_requires_grad(true);
  t_tape.push_back(TapeEntry{name, GradTarget(out), std::move(backward)});
}

void record_op(const char* name, std::vector<Tensor> /*inputs: the closure keeps what it needs*/,
               const Tensor& output, BackwardFn backward) {
  record_op(name, output, std::move(backward));
}

void accumulate_grad(const Tensor& t, const Tensor& g) { accumulate_grad(GradTarget(t), g); }

void accumulate_grad(const GradTarget& t, const Tensor& g) {
  if (!t.requires_grad() || !g.defined()) return;
  if (t.shape() != g.shape())
    throw std::logic_error("accumulate_grad: gradient shape " + shape_to_string(g.shape()) + " for tensor " +
                           shape_to_string(t.shape()));
  Tensor current = t.grad();
  if (!current.defined()) {
    t.set_grad(g.is_contiguous() ? g.clone() : g.contiguous().clone());
    return;
  }
  const Tensor src = g.is_contiguous() ? g : g.clone();
  // Vectorised and threaded: a ResNet block's input collects its two gradients here (16 MB at batch 16). In
  // place only into a buffer t.grad alone holds (`current` is one more handle to the same tensor); a buffer
  // another tensor also sees (add's gradient, passed on to both operands) gets the sum in a new buffer instead.
  if (current.has_storage() && current.storage().use_count() == 1 && current.is_contiguous()) {
    kernels::add_same_shape(current.data(), src.data(), current.data(), current.numel());
    return;
  }
  Tensor sum = Tensor::empty(t.shape());
  const Tensor old = current.contiguous();
  kernels::add_same_shape(old.data(), src.data(), sum.data(), sum.numel());
  t.set_grad(sum);
}

void accumulate_grad_passed_on(const GradTarget& t, const Tensor& g) {
  if (!t.requires_grad() || !g.defined()) return;
  if (t.grad().defined() || !g.is_contiguous() || !g.has_storage() || t.shape() != g.shape()) {
    accumulate_grad(t, g);
    return;
  }
  // A handle of its own over g's buffer: the buffer's owner count then says it is shared (accumulate_grad).
  t.set_grad(g.detach());
}

void accumulate_grad_owned(const Tensor& t, Tensor&& g) { accumulate_grad_owned(GradTarget(t), std::move(g)); }

void accumulate_grad_owned(const GradTarget& t, Tensor&& g) {
  if (!t.requires_grad() || !g.defined()) return;
  const bool sole_owner = g.has_storage() && g.storage().use_count() == 1 && g.is_contiguous() && g.offset() == 0 &&
                          !g.requires_grad();
  if (t.grad().defined() || !sole_owner || t.shape() != g.shape()) {
    accumulate_grad(t, g);
    return;
  }
  t.set_grad(g);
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
  // The forward is over: no op will look a recipe up, and the registry's references would keep the recipes'
  // inputs alive past the backwards that need them.
  t_recompute.clear();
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
    e.output.set_grad(Tensor());
    e = TapeEntry{};
  }
}

void clear_tape() {
  t_tape.clear();
  t_recompute.clear();
}
void set_backward_profile(std::vector<BackwardOpRecord>* sink) { t_profile = sink; }
size_t tape_size() { return t_tape.size(); }

}  // namespace omniloc
