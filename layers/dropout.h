// nn.Dropout(p). The randomness comes from an Rng owned by the model (Backbone::rng()), so a seeded model
// drops the same units on every run; identity in eval mode.
#pragma once

#include "engine/random.h"
#include "layers/layer.h"

namespace omniloc {

class Dropout : public Layer {
 public:
  Dropout(float p, Rng& rng);
  Tensor forward(const Tensor& x) override;
  float p() const { return p_; }
  void set_p(float p);

 private:
  float p_;
  Rng* rng_;
};

}  // namespace omniloc
