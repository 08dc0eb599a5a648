#include "layers/activation.h"

#include "engine/ops.h"
#include "layers/layer_trace.h"

namespace omniloc {

const char* activation_name(Activation a) {
  switch (a) {
    case Activation::None: return "none";
    case Activation::ReLU: return "relu";
    case Activation::Hardswish: return "hardswish";
    case Activation::Hardsigmoid: return "hardsigmoid";
    case Activation::SiLU: return "silu";
    case Activation::Sigmoid: return "sigmoid";
    case Activation::GELU: return "gelu";
  }
  return "?";
}

const char* activation_type_name(Activation a) {
  switch (a) {
    case Activation::None: return "Identity";
    case Activation::ReLU: return "ReLU";
    case Activation::Hardswish: return "Hardswish";
    case Activation::Hardsigmoid: return "Hardsigmoid";
    case Activation::SiLU: return "SiLU";
    case Activation::Sigmoid: return "Sigmoid";
    case Activation::GELU: return "GELU";
  }
  return "?";
}

Tensor apply_activation(Activation a, const Tensor& x, const Module& owner) {
  Tensor y = apply_activation(a, x);
  if (a != Activation::None) layer_trace::record_layer(owner, activation_type_name(a), x, y);
  return y;
}

Tensor apply_activation(Activation a, const Tensor& x) {
  switch (a) {
    case Activation::None: return x;
    case Activation::ReLU: return ops::relu(x);
    case Activation::Hardswish: return ops::hardswish(x);
    case Activation::Hardsigmoid: return ops::hardsigmoid(x);
    case Activation::SiLU: return ops::silu(x);
    case Activation::Sigmoid: return ops::sigmoid(x);
    case Activation::GELU: return ops::gelu(x);
  }
  return x;
}

}  // namespace omniloc
