// Parameter initialisers with torch.nn.init's formulas, drawn from omniloc's deterministic Rng
// (so the same seed gives the same weights everywhere; the values differ from PyTorch's generator).
#pragma once

#include "engine/random.h"
#include "engine/tensor.h"

namespace omniloc::init {

// fan_in = size(1) * receptive field; fan_out = size(0) * receptive field (torch's _calculate_fan_in_and_fan_out).
int64_t fan_in(const Tensor& w);
int64_t fan_out(const Tensor& w);

void normal_(Tensor& t, Rng& rng, float mean, float stddev);
void uniform_(Tensor& t, Rng& rng, float low, float high);
void constant_(Tensor& t, float value);
// kaiming_normal_(mode="fan_out", nonlinearity="relu"): std = sqrt(2 / fan_out).
void kaiming_normal_fan_out_(Tensor& w, Rng& rng);
// The default of nn.Conv2d / nn.Linear reset_parameters(): kaiming_uniform_(a = sqrt 5) for the weight, i.e.
// U(-1/sqrt(fan_in), 1/sqrt(fan_in)), and the bias (if defined) from the same bound.
void torch_default_(Tensor& weight, Tensor* bias, Rng& rng);
// trunc_normal_(std, a=-2, b=2) as torchvision's ConvNeXt and others use (rejection sampling).
void trunc_normal_(Tensor& t, Rng& rng, float stddev, float low = -2.0f, float high = 2.0f);

}  // namespace omniloc::init
