// The activations the backbones use, as an enum (for layers that take one as an option: Conv2dNormActivation,
// SqueezeExcitation) and as a parameter-free Layer (for Sequentials that list them, e.g. AlexNet's ReLUs).
#pragma once

#include <string>

#include "layers/layer.h"

namespace omniloc {

enum class Activation { None, ReLU, Hardswish, Hardsigmoid, SiLU, Sigmoid, GELU };

const char* activation_name(Activation a);
// torch.nn's class name ("ReLU", "Hardswish", ...; "Identity" for None), as the layer trace reports it.
const char* activation_type_name(Activation a);
// x unchanged for Activation::None; otherwise the engine's op (recorded for autograd like any op).
Tensor apply_activation(Activation a, const Tensor& x);
// The same, reported to the layer trace (layers/layer_trace.h) as a layer of `owner`.
Tensor apply_activation(Activation a, const Tensor& x, const Module& owner);

class ActivationLayer : public Layer {
 public:
  explicit ActivationLayer(Activation kind) : kind_(kind) {}
  Tensor forward(const Tensor& x) override { return apply_activation(kind_, x, *this); }
  Activation kind() const { return kind_; }

 private:
  Activation kind_;
};

}  // namespace omniloc
