// The FP32 Winograd weights as an inference forward keeps them (PackedConvWeights::winograd_source; the driver is
// conv2d_winograd.h). Its own header because conv2d.h's PackedConvWeights holds one and conv2d_winograd.h
// includes conv2d.h.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/kernels/cpu_features.h"

namespace omniloc::kernels {

// FP32 Winograd weights in lean mode (conv2d.h set_conv_winograd_lean; pack_conv_weights): the plain kernels,
// reordered so the weight transform reads them as vectors, and U made from them at every forward, a chunk of
// output channels at a time, into a per-thread scratch of at most kWinogradUChunkBytes. Held U is 16/9
// (F(2x2)) to 4x (F(4x4), F(2x2, 5x5)) the plain weights: ResNet-152's peak RSS is 1.70x its weights with it,
// 1.20x lean, at 6-8 % of its speed (docs/performance.md, "Memory").
struct WinogradSource {
  // Row panel r of mr output channels (rows past out_channels zero), input channel c: taps [kernel^2][mr] at
  // taps[((r * in_channels + c) * kernel^2) * mr].
  std::vector<float> taps;
  int64_t out_channels = 0, in_channels = 0;
  int kernel = 3;  // 3 or 5
  int tile = 2;    // output tile: 2 = F(2x2, 3x3) or F(2x2, 5x5), 4 = F(4x4, 3x3)
  int mr = 0;      // the rows of a panel: the micro-kernel's MR for `isa`
  Isa isa = Isa::Scalar;
  bool empty() const { return taps.empty(); }
  int positions() const { return tile == 4 || kernel == 5 ? 36 : 16; }
};
}  // namespace omniloc::kernels
