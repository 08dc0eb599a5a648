// Direct 1x1 convolution for few input channels (the inverted-residual blocks' expansion and projection
// convolutions, K = Cin <= kPointwiseDirectMaxK): Y[Cout, HW] = W[Cout, Cin] x X[Cin, HW] + bias per image,
// reading X and W in place instead of packing them for the GEMM. With K this small the GEMM's time goes to
// packing B and to its MR-row tile's padding (M = 16 in tiles of 14 is 28 rows of work), not to the FMAs.
// Register tiles of up to V::pointwise_rows output channels x V::pointwise_vectors vectors of pixels; the
// channel tiles follow Cout exactly (the last one is shorter), the pixels' last partial vector goes through
// a small buffer. Bias, residual and activation (conv2d_pointwise_activation.h) in the store.
// One entry per ISA (conv2d_pointwise.cpp scalar, _avx2.cpp, _avx512.cpp); pointwise_direct_forward
// dispatches on kernels::active_isa(). The oracle is conv2d_forward_reference (tests/engine/test_conv2d_pointwise.cpp).
#pragma once

#include <cstdint>

#include "engine/kernels/conv2d.h"

namespace omniloc::kernels {

struct PointwiseDirectArgs {
  int64_t batch = 1, in_channels = 1, out_channels = 1, pixels = 1;  // pixels = H * W (input = output)
  const float* x = nullptr;         // [N, Cin, pixels]
  const float* w = nullptr;         // [Cout, Cin]
  const float* bias = nullptr;      // [Cout] or null
  const float* residual = nullptr;  // [N, Cout, pixels] or null, added before the activation; may not alias y
  float* y = nullptr;               // [N, Cout, pixels]
  ConvActivation activation = ConvActivation::None;
};

// Up to this many input channels the direct kernel beats the packed FP32 GEMM on the 1x1 layers of
// MobileNetV3-L (K 16..240) and ResNet-152 (K 64, 256) in bench_conv's packed / packed_gemm rows
// (docs/convolution.md); the GEMM's panels stay for deeper K and for BF16 packing.
constexpr int64_t kPointwiseDirectMaxK = 256;
// Whether pack_conv_weights keeps the plain weights for the direct kernel instead of GEMM panels.
bool pointwise_direct_pays(const ConvGeometry& g);

using PointwiseDirectFn = void (*)(const PointwiseDirectArgs& a);
PointwiseDirectFn pointwise_direct_scalar();
PointwiseDirectFn pointwise_direct_avx2();
PointwiseDirectFn pointwise_direct_avx512();

// The kernel of the active ISA; threads over pixel blocks (OpenMP) when the layer is big enough.
void pointwise_direct_forward(const PointwiseDirectArgs& a);

}  // namespace omniloc::kernels
