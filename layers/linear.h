// nn.Linear: "weight" [out, in], "bias" [out]; y = x W^T + b over the last dimension.
#pragma once

#include "engine/kernels/linear_bf16.h"
#include "engine/kernels/linear_int8.h"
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

 protected:
  void on_mode_change() override { bf16_ = {}, int8_ = {}; }
  // With kernels::linear_int8_enabled() or packing_precision() == Bf16: quantises or rounds the weights now and
  // releases the plain copy.
  void on_prepare_inference() override;

 private:
  // The weights for inference in INT8 (kernels::linear_int8_enabled(), --int8-linear) or else in BF16
  // (--precision bf16), made on the first such call or at prepare_inference(); null otherwise (FP32).
  const kernels::LinearWeightsInt8* int8_weights();
  const kernels::LinearWeightsBf16* bf16_weights();

  int64_t in_, out_;
  kernels::LinearWeightsBf16 bf16_;
  kernels::LinearWeightsInt8 int8_;
};

}  // namespace omniloc
