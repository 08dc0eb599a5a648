// Direct convolution kernels that vectorise along W over a zero-padded, stride-phase-split copy of each input
// plane (conv2d_depthwise_impl.h): depthwise (groups == Cin == Cout: every channel is an independent plane)
// forward and backward, and grouped convolutions with few channels per group (ResNeXt, conv2d_grouped_impl.h)
// forward and backward.
// One entry per ISA; conv2d.cpp dispatches on kernels::active_isa().
#pragma once

#include "engine/kernels/conv2d.h"

namespace omniloc::kernels {

struct DepthwiseKernels {
  void (*forward)(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y,
                  ConvActivation act);
  void (*backward_input)(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x);
  void (*backward_weight)(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w);
  // Any groups; meant for small Cin/G and Cout/G.
  void (*grouped_forward)(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y,
                          ConvActivation act);
  void (*grouped_backward_input)(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x);
  void (*grouped_backward_weight)(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w);
};

DepthwiseKernels depthwise_kernels_scalar();
DepthwiseKernels depthwise_kernels_avx2();
DepthwiseKernels depthwise_kernels_avx512();

}  // namespace omniloc::kernels
