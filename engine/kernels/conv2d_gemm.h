// Internal to the convolution kernels: the GEMM-based forward and backward of the training path (Pointwise and
// Im2colGemm, and the gradients of Winograd's shapes), called by conv2d.cpp's entry points with the same
// arguments and contracts (conv2d.h). grad_x and grad_w are overwritten.
#pragma once

#include "engine/kernels/conv2d.h"

namespace omniloc::kernels {

void conv2d_gemm_forward(const ConvGeometry& g, const float* x, const float* w, const float* bias, ConvActivation act,
                         float* y);
void conv2d_gemm_backward_input(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x);
void conv2d_gemm_backward_weight(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w);

}  // namespace omniloc::kernels
