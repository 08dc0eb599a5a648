// A strided convolution whose kernel spans three strides (AlexNet's 3 -> 64 11x11 stride-4 stem: ceil(11 / 4) = 3)
// run as a 3x3 stride-1 convolution on the input rearranged space-to-depth, for inference.
//
// With stride s, y[o][oh][ow] = sum_{c, kh, kw} W[o][c][kh][kw] x[c][s oh + kh - pad][s ow + kw - pad]. Writing
// kh = s a + r and kw = s b + t (a, b in 0..2; r, t in 0..s-1):
//   x'[(c s + r) s + t][i][j] = x[c][s i + r - pad_h][s j + t - pad_w]   (0 outside x),  i < Ho + 2, j < Wo + 2
//   W'[o][(c s + r) s + t][a][b] = W[o][c][s a + r][s b + t]            (0 where s a + r >= Kh or s b + t >= Kw)
//   y[o][oh][ow] = sum_{c', a, b} W'[o][c'][a][b] x'[c'][oh + a][ow + b]: a 3x3, stride 1, unpadded convolution.
// The products are the same ones plus zeros (AlexNet: 48 x 9 = 432 taps for 363), but the new layer has 48 input
// channels and runs on Winograd (36 multiplies per 16 outputs instead of 9 x 16) with stride-1 reads, where the
// original's im2col gathered every fourth float for a K = 363 panel: the stem took 35 % of the BF16 peak.
//
// pack_conv_weights takes it where space_to_depth_pays(g) (and Winograd and this switch are on); the packed layer
// holds the 3x3 layer's own PackedConvWeights, and conv2d_forward_packed rearranges x into a per-thread scratch
// and runs those. OMNILOC_SPACE_TO_DEPTH=0 or set_conv_space_to_depth(false) keeps the im2col GEMM (for weights
// packed afterwards). Training keeps the GEMM.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/kernels/conv2d.h"

namespace omniloc::kernels {

bool conv_space_to_depth_enabled();
void set_conv_space_to_depth(bool enabled);

// Strides equal (>= 2), square kernel of 2s+1 .. 3s taps, undilated, one group, at least 16 channels after the
// rearrangement and 16 out.
bool space_to_depth_supports(const ConvGeometry& g);
// The 3x3 layer's geometry for g's input: [N, Cin s^2, Ho + 2, Wo + 2], stride 1, no padding.
ConvGeometry space_to_depth_geometry(const ConvGeometry& g);
// W' [Cout][Cin s^2][3][3] from W [Cout][Cin][Kh][Kw].
std::vector<float> space_to_depth_weights(const ConvGeometry& g, const float* w);
// x' for every image of x (x' sized as space_to_depth_geometry says); threads over the planes.
void space_to_depth_input(const ConvGeometry& g, const float* x, float* x2);

}  // namespace omniloc::kernels
