// nn.Sequential: owns its layers and registers them as "0", "1", ... in order, so parameter-free layers
// (ReLU, pools, Dropout) take up an index exactly as in torchvision (AlexNet's classifier.1, .4, .6).
//
//   Sequential s;
//   s.add<Conv2d>(Conv2dConfig{.in_channels = 3, .out_channels = 64, .kernel_h = 3, .kernel_w = 3});
//   s.add<ActivationLayer>(Activation::ReLU);     // "1", no tensors
//   Conv2d& c = s.get<Conv2d>(0);
#pragma once

#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "layers/layer.h"

namespace omniloc {

class Sequential : public Layer {
 public:
  Sequential() = default;

  Layer& add(std::unique_ptr<Layer> layer);
  template <class L, class... Args>
  L& add(Args&&... args) {
    return static_cast<L&>(add(std::make_unique<L>(std::forward<Args>(args)...)));
  }

  Tensor forward(const Tensor& x) override;
  size_t size() const { return layers_.size(); }
  Layer& operator[](size_t i) { return *layers_.at(i); }
  // The i-th layer as its concrete type; throws std::logic_error if it is something else.
  template <class L>
  L& get(size_t i) {
    auto* p = dynamic_cast<L*>(layers_.at(i).get());
    if (!p) throw std::logic_error("Sequential::get: layer " + std::to_string(i) + " has another type");
    return *p;
  }

 private:
  std::vector<std::unique_ptr<Layer>> layers_;
};

}  // namespace omniloc
