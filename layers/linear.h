// nn.Linear: "weight" [out, in], "bias" [out]; y = x W^T + b over the last dimension.
#pragma once

#include "engine/random.h"
#include "layers/layer.h"

namespace omniloc {

class Linear : public Layer {
 public:
  Linear(int64_t in_features, int64_t out_features, bool bias = true);
  Tensor forward(const Tensor& x) override;
  void reset_default(Rng& rng);  // nn.Linear.reset_parameters
  int64_t in_features() const { return in_; }
  int64_t out_features() const { return out_; }

  Tensor weight;
  Tensor bias;

 private:
  int64_t in_, out_;
};

}  // namespace omniloc
