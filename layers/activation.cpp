#include "layers/activation.h"

#include "engine/ops.h"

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
