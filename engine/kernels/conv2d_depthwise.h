// Direct depthwise convolution (groups == Cin == Cout): every channel is an independent H x W plane, so the
// kernels vectorise along W over a zero-padded, stride-phase-split copy of each plane (see
// conv2d_depthwise_impl.h). One entry per ISA; conv2d.cpp dispatches on kernels::active_isa().
#pragma once

#include "engine/kernels/conv2d.h"

namespace omniloc::kernels {

struct DepthwiseKernels {
  void (*forward)(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y, bool relu);
  void (*backward_input)(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x);
  void (*backward_weight)(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w);
};

DepthwiseKernels depthwise_kernels_scalar();
DepthwiseKernels depthwise_kernels_avx2();
DepthwiseKernels depthwise_kernels_avx512();

}  // namespace omniloc::kernels
