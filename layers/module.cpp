#include "layers/module.h"

#include <malloc.h>

#include <set>
#include <sstream>
#include <stdexcept>

namespace omniloc {

namespace {
std::string join(const std::string& prefix, const std::string& name) {
  return prefix.empty() ? name : prefix + "." + name;
}
}  // namespace

void append_key_list(std::ostream& os, const char* what, const std::vector<std::string>& keys) {
  if (keys.empty()) return;
  os << "\n  " << keys.size() << " " << what << ":";
  for (size_t i = 0; i < keys.size() && i < 20; ++i) os << "\n    " << keys[i];
  if (keys.size() > 20) os << "\n    ... and " << (keys.size() - 20) << " more";
}

void Module::register_parameter(const std::string& name, Tensor& t) { parameters_.emplace_back(name, &t); }
void Module::register_buffer(const std::string& name, Tensor& t) { buffers_.emplace_back(name, &t); }
void Module::register_module(const std::string& name, Module& m) { children_.emplace_back(name, &m); }

std::vector<std::pair<std::string, Tensor*>> Module::named_parameters(const std::string& prefix) {
  std::vector<std::pair<std::string, Tensor*>> out;
  for (auto& [n, t] : parameters_) out.emplace_back(join(prefix, n), t);
  for (auto& [n, m] : children_) {
    auto sub = m->named_parameters(join(prefix, n));
    out.insert(out.end(), sub.begin(), sub.end());
  }
  return out;
}

std::vector<std::pair<std::string, Tensor*>> Module::named_buffers(const std::string& prefix) {
  std::vector<std::pair<std::string, Tensor*>> out;
  for (auto& [n, t] : buffers_) out.emplace_back(join(prefix, n), t);
  for (auto& [n, m] : children_) {
    auto sub = m->named_buffers(join(prefix, n));
    out.insert(out.end(), sub.begin(), sub.end());
  }
  return out;
}

std::vector<std::pair<std::string, Tensor*>> Module::named_tensors(const std::string& prefix) {
  std::vector<std::pair<std::string, Tensor*>> out;
  for (auto& [n, t] : parameters_) out.emplace_back(join(prefix, n), t);
  for (auto& [n, t] : buffers_) out.emplace_back(join(prefix, n), t);
  for (auto& [n, m] : children_) {
    auto sub = m->named_tensors(join(prefix, n));
    out.insert(out.end(), sub.begin(), sub.end());
  }
  return out;
}

std::vector<std::pair<std::string, Module*>> Module::named_modules(const std::string& prefix) {
  std::vector<std::pair<std::string, Module*>> out{{prefix, this}};
  for (auto& [n, m] : children_) {
    auto sub = m->named_modules(join(prefix, n));
    out.insert(out.end(), sub.begin(), sub.end());
  }
  return out;
}

std::vector<Tensor> Module::parameters() {
  std::vector<Tensor> out;
  for (auto& [n, t] : named_parameters()) out.push_back(*t);
  return out;
}

void Module::check_trainable(const char* what) const {
  if (inference_only_)
    throw std::logic_error(std::string(what) +
                           ": the model was prepared for inference only (its plain weights were released once "
                           "packed); load it again to train it, change its weights or export them");
}

void Module::prepare_inference() {
  if (inference_only_) return;
  // glibc raises its mmap threshold (up to 32 MB) each time a large mapped block is freed, after which large
  // buffers come from the heap, where freed ones stay as free chunks. Fixing the threshold keeps every block
  // above it a mapping of its own, so the plain weights released below really leave the process.
  static const bool fixed_threshold = mallopt(M_MMAP_THRESHOLD, 128 * 1024) == 1;
  (void)fixed_threshold;
  eval();
  for (auto& [name, m] : named_modules()) {
    for (auto& [n, t] : m->parameters_) t->set_requires_grad(false);
    m->on_prepare_inference();
    m->inference_only_ = true;
  }
}

void Module::load_state_dict(const std::map<std::string, Tensor>& state, bool strict) {
  check_trainable("load_state_dict");
  auto mine = named_tensors();
  std::set<std::string> known;
  std::vector<std::string> missing, mismatched, unexpected;
  for (auto& [name, t] : mine) {
    known.insert(name);
    auto it = state.find(name);
    if (it == state.end()) {
      if (strict) missing.push_back(name);
      continue;
    }
    if (it->second.shape() != t->shape())
      mismatched.push_back(name + " (expected " + shape_to_string(t->shape()) + ", got " +
                           shape_to_string(it->second.shape()) + ")");
  }
  for (auto& [name, t] : state)
    if (!known.count(name)) unexpected.push_back(name);
  if (!missing.empty() || !mismatched.empty() || !unexpected.empty()) {
    std::ostringstream os;
    os << "state_dict does not match the model:";
    append_key_list(os, "missing keys", missing);
    append_key_list(os, "unexpected keys", unexpected);
    append_key_list(os, "shape mismatches", mismatched);
    throw std::invalid_argument(os.str());
  }
  for (auto& [name, t] : mine) {
    auto it = state.find(name);
    if (it != state.end()) t->copy_(it->second);
  }
  weights_changed();
}

std::map<std::string, Tensor> Module::state_dict() {
  check_trainable("state_dict");
  std::map<std::string, Tensor> out;
  for (auto& [name, t] : named_tensors()) out.emplace(name, *t);
  return out;
}

void Module::train(bool on) {
  if (inference_only_) {
    // Eval mode is all it can be in, and nothing changed: the packed weights must survive.
    if (on) check_trainable("train");
    return;
  }
  training_ = on;
  for (auto& [n, m] : children_) m->train(on);
  on_mode_change();
}

void Module::weights_changed() {
  check_trainable("weights_changed");
  for (auto& [n, m] : named_modules()) m->on_mode_change();
}

void Module::zero_grad() {
  for (auto& [n, t] : named_parameters()) t->zero_grad();
}

}  // namespace omniloc
