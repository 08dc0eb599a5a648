// Folding an eval-mode BatchNorm into the convolution (or linear layer) that feeds it, for inference:
//   bn(conv(x; w, b)) = conv(x; w', b')  with  s = gamma / sqrt(running_var + eps),
//   w'[co, ...] = w[co, ...] * s[co],   b'[co] = (b[co] - running_mean[co]) * s[co] + beta[co].
// Computed in double, rounded once. The result carries no autograd history (inference only).
#pragma once

#include "engine/tensor.h"

namespace omniloc::ops {

struct FoldedConv {
  Tensor weight;  // conv_weight's shape
  Tensor bias;    // [Cout]
};

// conv_weight [Cout, ...] (conv [Cout, Cin/G, Kh, Kw] or linear [Cout, Cin]); conv_bias [Cout] or undefined
// (zero); bn_weight / bn_bias [Cout] or undefined (1 / 0); running_mean, running_var [Cout].
FoldedConv fold_batch_norm(const Tensor& conv_weight, const Tensor& conv_bias, const Tensor& bn_weight,
                           const Tensor& bn_bias, const Tensor& running_mean, const Tensor& running_var, float eps);

}  // namespace omniloc::ops
