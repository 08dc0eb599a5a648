// A Module with one tensor in and one tensor out: what Sequential chains (conv, norm, activation, pool, ...).
#pragma once

#include "engine/tensor.h"
#include "layers/module.h"

namespace omniloc {

class Layer : public Module {
 public:
  virtual Tensor forward(const Tensor& x) = 0;
  Tensor operator()(const Tensor& x) { return forward(x); }
};

}  // namespace omniloc
