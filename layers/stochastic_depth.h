// torchvision.ops.StochasticDepth(p, "row"): in training, each sample's residual branch is dropped with
// probability p and the survivors scaled by 1 / (1 - p); identity in eval mode (and when p == 0). The
// randomness comes from the model's Rng, so a seeded model drops the same samples on every run.
#pragma once

#include "engine/random.h"
#include "layers/layer.h"

namespace omniloc {

class StochasticDepth : public Layer {
 public:
  StochasticDepth(float p, Rng& rng);
  Tensor forward(const Tensor& x) override;
  float p() const { return p_; }

 private:
  float p_;
  Rng* rng_;
};

}  // namespace omniloc
