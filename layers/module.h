// The base of every layer, block and backbone: named parameters, buffers and children, as torch.nn.Module.
//
// A module registers its members under torchvision's names, so named_tensors() yields exactly the keys of
// torchvision's state_dict, in the same order (own parameters, own buffers, then children in registration
// order), and a checkpoint maps one to one:
//
//   class Bottleneck : public Module {
//     Conv2d conv1; BatchNorm2d bn1; ...
//     Bottleneck(...) { register_module("conv1", conv1); register_module("bn1", bn1); ... }
//   };
//
// Members are owned by the subclass (plain members or unique_ptrs); the registry holds non-owning pointers,
// so a Module is neither copyable nor movable.
#pragma once

#include <iosfwd>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "engine/tensor.h"

namespace omniloc {

// "\n  N what:" then up to 20 of `keys`, one per line, and how many more: the key lists of the
// state_dict-mismatch errors (Module::load_state_dict, models/state_dict.cpp). Nothing when `keys` is empty.
void append_key_list(std::ostream& os, const char* what, const std::vector<std::string>& keys);

class Module {
 public:
  Module() = default;
  virtual ~Module() = default;
  Module(const Module&) = delete;
  Module& operator=(const Module&) = delete;

  // Dotted names as in torchvision's state_dict ("layer3.35.bn2.running_var").
  std::vector<std::pair<std::string, Tensor*>> named_parameters(const std::string& prefix = "");
  std::vector<std::pair<std::string, Tensor*>> named_buffers(const std::string& prefix = "");
  std::vector<std::pair<std::string, Tensor*>> named_tensors(const std::string& prefix = "");  // state_dict order
  std::vector<std::pair<std::string, Module*>> named_modules(const std::string& prefix = "");  // self first
  std::vector<Tensor> parameters();

  // Copies values in by name. Every key must exist with the right shape; with `strict`, every tensor of the
  // module must be given too. Errors list every missing, unexpected and mis-shaped key.
  void load_state_dict(const std::map<std::string, Tensor>& state, bool strict = true);
  std::map<std::string, Tensor> state_dict();

  void train(bool on = true);  // sets the mode of this module and every child
  void eval() { train(false); }
  bool is_training() const { return training_; }

  void zero_grad();  // drops the gradients of all parameters

  // Tells every module that parameter or buffer values changed behind its back (an optimiser step, a manual
  // copy), so cached derived data (eval-mode BN-folded weights) is recomputed. train(), eval() and
  // load_state_dict() do this themselves.
  void weights_changed();

  // Inference-only mode, for a model that will only ever run forward (omniloc infer and bench, the
  // Localizer): switches to eval mode, stops every parameter requiring grad, and lets each module, parents
  // before children, pack its weights for the inference kernels now and release the plain copy the packed
  // form replaces (Tensor::release_storage), one layer at a time, so the model holds about one copy of its
  // weights and never two. Afterwards train(true), state_dict(), load_state_dict() and weights_changed()
  // throw std::logic_error, and so does reading a released tensor's data: compute anything that needs
  // every weight (model_fingerprint) first. Irreversible: load the model again to train or export it.
  void prepare_inference();
  bool inference_only() const { return inference_only_; }
  // Throws std::logic_error naming `what` when this module was prepared for inference only.
  void check_trainable(const char* what) const;

 protected:
  void register_parameter(const std::string& name, Tensor& t);
  void register_buffer(const std::string& name, Tensor& t);
  void register_module(const std::string& name, Module& m);
  // Called by train(), load_state_dict() and weights_changed() on every module of the tree; override to
  // react (e.g. drop folded inference weights).
  virtual void on_mode_change() {}
  // Called by prepare_inference() on every module of the tree, parents before children: pack what this
  // module packs and release_storage() what the packs replace (a child then sees the weights released).
  virtual void on_prepare_inference() {}

 private:
  std::vector<std::pair<std::string, Tensor*>> parameters_;
  std::vector<std::pair<std::string, Tensor*>> buffers_;
  std::vector<std::pair<std::string, Module*>> children_;
  bool training_ = true;
  bool inference_only_ = false;
};

}  // namespace omniloc
