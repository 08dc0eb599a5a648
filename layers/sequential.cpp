#include "layers/sequential.h"

namespace omniloc {

Layer& Sequential::add(std::unique_ptr<Layer> layer) {
  if (!layer) throw std::invalid_argument("Sequential::add: null layer");
  layers_.push_back(std::move(layer));
  Layer& l = *layers_.back();
  register_module(std::to_string(layers_.size() - 1), l);
  l.train(is_training());
  return l;
}

Tensor Sequential::forward(const Tensor& x) {
  Tensor y = x;
  for (auto& l : layers_) y = l->forward(y);
  return y;
}

}  // namespace omniloc
