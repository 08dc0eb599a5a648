// An inverted-residual block's first two convolutions in one pass (inference): the expansion 1x1
// (Cin -> Ce, bias, activation) and the depthwise KxK (Ce channels, bias, activation) that reads its output.
//
// Unfused, the expanded map goes to memory and back (MobileNetV3-L's features.2: 64 x 64 x 256 floats, 4 MiB
// written by the 1x1 and read again by the depthwise). Here the output rows are cut into bands; for each band
// and block of expanded channels, the expansion computes just the input rows that band reads (its halo rows
// twice, once per neighbouring band) straight into the depthwise kernel's zero-padded, stride-phase-split rows
// (conv2d_depthwise_impl.h), a scratch of ~100 KiB that stays in L2, and the depthwise runs on it at once.
// Only the block's input and the depthwise's output touch memory.
//
// The kernel is written once against the depthwise kernels' vector types (conv2d_expand_depthwise_impl.h)
// and instantiated in conv2d_depthwise.cpp (scalar), conv2d_depthwise_avx2.cpp and conv2d_depthwise_avx512.cpp.
// The oracle: the two convolutions by conv2d_forward_reference (tests/engine/test_conv2d_expand_depthwise.cpp).
#pragma once

#include <cstdint>

#include "engine/kernels/conv2d.h"

namespace omniloc::kernels {

struct ExpandDepthwiseArgs {
  // The depthwise convolution (in_channels = out_channels = groups = Ce, the expanded channels); its batch and
  // input size are the block's.
  ConvGeometry depthwise;
  int64_t in_channels = 1;                             // Cin, the expansion's input channels
  const float* x = nullptr;                            // [N, Cin, H, W]
  const float* expand_weight = nullptr;                // [Ce, Cin]; null: no expansion (Cin = Ce, x goes to the
                                                       // depthwise as it is: a block whose expansion ratio is 1)
  const float* expand_bias = nullptr;                  // [Ce] or null
  ConvActivation expand_activation = ConvActivation::None;
  const float* depthwise_weight = nullptr;             // [Ce, 1, Kh, Kw]
  const float* depthwise_bias = nullptr;               // [Ce] or null
  ConvActivation depthwise_activation = ConvActivation::None;
  // Optional projection 1x1 (Ce -> out_channels, bias, residual added before its activation), run on each band's
  // depthwise outputs while they are in L2 (a block without squeeze-excitation): y is then its output.
  const float* project_weight = nullptr;               // [Cout, Ce] or null (no projection)
  const float* project_bias = nullptr;                 // [Cout] or null
  const float* residual = nullptr;                     // [N, Cout, Ho, Wo] or null; may not alias y
  ConvActivation project_activation = ConvActivation::None;
  int64_t out_channels = 0;                            // Cout (with a projection)
  float* y = nullptr;                                  // [N, Ce, Ho, Wo], or [N, Cout, Ho, Wo] when projected
};

// With the projection: the depthwise outputs exist a band at a time, in a buffer that stays in L2, and the
// projection (the direct pointwise kernel's tiles) writes the block's output rows from it; a work item is then
// (image, band), its channel blocks one after the other.
//
// Whether the fused kernel beats the two convolutions on this block (the inference path's choice): 3x3 kernels
// whose expanded map is at least kExpandDepthwiseMinBytes per image, i.e. only where writing and reading the
// expanded map costs more than the fused kernel's halo rows and row copies. Measured on MobileNetV3-L, one
// thread, CPU clock (docs/convolution.md): features.2 (16->64, 64x256, 4 MiB expanded) 1.06x in bench_conv's
// expand_dw rows and 0.805 -> 0.564 ms for the block in the model's profile; every other block (<= 1.2 MiB
// expanded) was 0.90-0.99x in bench_conv and within noise or slower in the model.
constexpr int64_t kExpandDepthwiseMinBytes = 2 * 1024 * 1024;
bool expand_depthwise_pays(const ConvGeometry& depthwise);
// The same with the projection too (a block without squeeze-excitation): 3x3 kernels whose depthwise output,
// the map the projection no longer reads from memory, is at least kExpandDepthwiseProjectMinBytes per image
// (MobileNetV3-L's features.1, 2 and 3 at 128x512, 1-1.2 MiB each; features.7-10, 0.2-0.25 MiB, stay unfused).
constexpr int64_t kExpandDepthwiseProjectMinBytes = 1024 * 1024;
bool expand_depthwise_project_pays(const ConvGeometry& depthwise);

// The projection's input channels at most (the direct pointwise kernel's partial-vector buffer).
constexpr int64_t kExpandDepthwiseMaxProjectK = 512;

// Throws std::invalid_argument (with the geometry) unless args.depthwise is a valid depthwise convolution, the
// pointers are set, no expansion means Cin = Ce, and a projection has 1.. output channels from at most
// kExpandDepthwiseMaxProjectK (a residual only with one).
void validate(const ExpandDepthwiseArgs& args);

using ExpandDepthwiseFn = void (*)(const ExpandDepthwiseArgs& args);
ExpandDepthwiseFn expand_depthwise_scalar();
ExpandDepthwiseFn expand_depthwise_avx2();
ExpandDepthwiseFn expand_depthwise_avx512();

// The kernel of the active ISA (kernels::active_isa()); threads over (image, band, channel block) when the
// layer is big enough and no parallel region is running.
void expand_depthwise_forward(const ExpandDepthwiseArgs& args);

}  // namespace omniloc::kernels
