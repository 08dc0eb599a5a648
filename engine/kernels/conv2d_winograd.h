// Winograd F(2x2, 3x3) convolution for inference: 3x3, stride 1, undilated, ungrouped kernels (ResNet's
// bottleneck 3x3s, EfficientNetV2's fused-MBConv 3x3s, AlexNet's conv3-5). Each 2x2 block of outputs is computed
// from a 4x4 block of inputs with 16 multiplies per (input, output) channel pair instead of 36 (2.25x fewer):
//   Y = A^T [ (G g G^T) .* (B^T d B) ] A
// summed over input channels, which turns into 16 independent GEMMs (one per position xi of the 4x4 transform
// domain): M_xi [Cout, tiles] = U_xi [Cout, Cin] x V_xi [Cin, tiles]. The transformed weights U are packed once
// (16 PackedA, 16/9 the size of the plain 3x3 weights); the input transform V and the GEMM results M are
// computed for a block of tile rows at a time into per-thread scratch so they stay in cache.
//
// Exactness: G's entries are 0, 1 and 1/2 and B's and A's are 0 and +-1, so on small integers every
// intermediate is a multiple of 1/4 and the result equals the reference bit for bit (the exact tests rely on
// it). On real data the rounding differs from the direct sum (docs/convolution.md gives the measured error).
#pragma once

#include <vector>

#include "engine/kernels/conv2d.h"

namespace omniloc::kernels {

// The geometries the Winograd path runs: 3x3, stride 1, dilation 1, groups 1, padding 0..2.
bool winograd_supports(const ConvGeometry& g);
// F(2x2, 5x5) (AlexNet's features.3; FP32 arithmetic, in BF16 packing too): 5x5, stride 1, undilated,
// ungrouped, padding 0..4. 6x6 input blocks give 2x2 outputs with 36 multiplies per channel pair instead of 100
// (2.78x fewer); the same six points as F(4x4, 3x3), so the same B^T and the same kind of rounding (bounded in
// the tests); U is 36/25 of the plain weights. pack_conv_weights takes it for such layers with >= 16 channels in
// and out while switched on (OMNILOC_WINOGRAD_5X5=0 or set_winograd_5x5(false) keeps the im2col GEMM).
bool winograd5_supports(const ConvGeometry& g);
bool winograd_5x5_enabled();
void set_winograd_5x5(bool enabled);

// The 16 transformed weight matrices U_xi = (G g G^T)_xi, each [Cout, Cin], packed for sgemm_packed_a in
// `precision` (Bf16: U rounded to bfloat16 once, the transformed input V rounded as the GEMM packs it, FP32
// sums and transforms; on small integers U and V are exact in bfloat16 too).
//
// With tile = 4, F(4x4, 3x3) instead (FP32 only): 6x6 input blocks give 4x4 outputs with 36 multiplies per
// channel pair, 2.25 per output where F(2x2, 3x3) has 4 (1.78x fewer), so 36 matrices U_xi (4x the plain 3x3
// weights). Its transforms have entries up to 8 and G's are 1/4, 1/6, 1/12, 1/24, so it is not exact on small
// integers and rounds more than F(2x2): on O(1) random layers with 32-96 input channels its largest error is
// 3.5-8.8e-6 of the largest output, 6-10x the im2col GEMM's (F(2x2): below the GEMM's);
// tests/engine/test_conv2d_winograd.cpp bounds it against the reference in double. It needs 4x4 output blocks
// to be worth its transforms: pack_conv_weights takes it for layers with at most kWinogradF4MaxInChannels input
// channels, in these backbones the layers with large maps.
std::vector<PackedA> winograd_pack_weights(const ConvGeometry& g, const float* w,
                                           Precision precision = Precision::Fp32, int tile = 2);
// The FP32 driver on held U for output channels [co_base, co_base + u[0].m()) only (ReLU or no activation):
// winograd_forward on the whole layer, and the lean driver (conv2d_winograd_lean.cpp) on a chunk of U it made.
void winograd_forward_rows(const ConvGeometry& g, const float* x, const std::vector<PackedA>& u, int64_t co_base,
                           const float* bias, float* y, ConvActivation act, const float* residual);

// Lean mode (conv2d.h set_conv_winograd_lean): WinogradSource, the FP32 plain kernels U is made from at each
// forward (engine/kernels/winograd_source.h); the driver is conv2d_winograd_lean.cpp.
// `w` [Cout, Cin, r, r] for g (winograd_supports or winograd5_supports; tile 2 or, for 3x3, 4), for the active ISA.
WinogradSource winograd_prepare_source(const ConvGeometry& g, const float* w, int tile = 2);
constexpr int64_t kWinogradUChunkBytes = int64_t(9) << 19;  // 4.5 MiB: ResNet-152's layer3 U (4.2 MiB) in one chunk
// y = act(conv(x) + bias + residual) as winograd_forward with packed U, the U made on the fly.
void winograd_forward(const ConvGeometry& g, const float* x, const WinogradSource& w, const float* bias, float* y,
                      ConvActivation act, const float* residual);

// The weight gradient of a 3x3 stride-1 layer (winograd_supports(g)) through F(2x2, 3x3), for training:
// grad_w [Cout, Cin, 3, 3] (overwritten) from x [N, Cin, H, W] and grad_y [N, Cout, Ho, Wo]; 16 GEMMs over the
// tiles of a chunk of images whose transformed input and gradient take at most chunk_floats
// (conv2d_winograd_backward.cpp). Exact on small integers, as the forward.
constexpr int64_t kWinogradWeightGradChunkFloats = int64_t(4) << 20;  // 16 MiB
void winograd_backward_weight(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w,
                              int64_t chunk_floats = kWinogradWeightGradChunkFloats);

// The output tile (2 or 4) of g's packed weights `u`: 16 matrices F(2x2, 3x3), 36 F(4x4, 3x3) or, for a 5x5
// kernel, F(2x2, 5x5).
int winograd_tile(const ConvGeometry& g, const std::vector<PackedA>& u);
constexpr int64_t kWinogradF4MaxInChannels = 128;
// F(4x4, 3x3) for the layers it pays on (FP32): on by default; OMNILOC_WINOGRAD_F4=0 in the environment, or
// set_winograd_f4(false), keeps F(2x2, 3x3) everywhere (the A/B switch).
bool winograd_f4_enabled();
void set_winograd_f4(bool enabled);
// Sets the switch for a scope (tests that rely on F(2x2)'s exactness on small integers).
class ScopedWinogradF4 {
 public:
  explicit ScopedWinogradF4(bool enabled) : previous_(winograd_f4_enabled()) { set_winograd_f4(enabled); }
  ~ScopedWinogradF4() { set_winograd_f4(previous_); }
  ScopedWinogradF4(const ScopedWinogradF4&) = delete;
  ScopedWinogradF4& operator=(const ScopedWinogradF4&) = delete;

 private:
  bool previous_;
};

// y [N, Cout, Ho, Wo] = act(conv(x) + bias + residual); bias and residual may be null; residual must not alias y.
// ReLU runs in the output transform; Hardswish and SiLU in one pass over y afterwards, with the element-wise
// ops' vector kernel (kernels::unary_forward).
void winograd_forward(const ConvGeometry& g, const float* x, const std::vector<PackedA>& u, const float* bias,
                      float* y, ConvActivation act, const float* residual);
// The same with ReLU or nothing.
void winograd_forward(const ConvGeometry& g, const float* x, const std::vector<PackedA>& u, const float* bias,
                      float* y, bool relu, const float* residual);

// The transforms, one set per ISA (plain loops compiled with each ISA's flags: conv2d_winograd_impl.h).
struct WinogradBlock {
  int64_t in_h = 0, in_w = 0, pad_h = 0, pad_w = 0, out_h = 0, out_w = 0;
  int64_t tile = 2;          // outputs per tile side: 2 for F(2x2, 3x3) and F(2x2, 5x5), 4 for F(4x4, 3x3)
  int64_t kernel = 3;        // 3 or 5
  int64_t tiles_w = 0;       // ceil(out_w / tile)
  int64_t first_row = 0;     // the block's first tile row
  int64_t rows = 0;          // tile rows in the block; tile t = (ty - first_row) * tiles_w + tx
  int64_t tiles() const { return rows * tiles_w; }
};
// Block `job % blocks_per_image` of image `job / blocks_per_image`: its rows_per_block tile rows (the last block
// of an image may have fewer) of g's map, whose tiles are ceil(out_h / tile) x ceil(out_w / tile). Both
// drivers, FP32 and BF16, cut their work this way.
WinogradBlock winograd_block(const ConvGeometry& g, int64_t rows_per_block, int64_t blocks_per_image, int64_t job,
                             int64_t tile = 2);
using WinogradInputFn = void (*)(const WinogradBlock& b, const float* plane, float* v, int64_t xi_stride,
                                 float* scratch);
using WinogradOutputFn = void (*)(const WinogradBlock& b, const float* m, int64_t xi_stride, float bias,
                                  const float* residual_plane, bool relu, float* y_plane, float* scratch);
using WinogradWeightFn = void (*)(int kind, int mr, const float* src, int64_t count, float* u, int64_t xi_stride);
struct WinogradTransforms {
  // V_xi[t] = (B^T d_t B)_xi for one input channel plane [in_h, in_w]: writes v[xi * xi_stride + t].
  WinogradInputFn input;
  // One output channel: y_plane [out_h, out_w] = act((A^T m_t A) + bias + residual) for the block's tiles,
  // reading m[xi * xi_stride + t]; residual_plane may be null.
  WinogradOutputFn output;
  // The same for F(4x4, 3x3) and F(2x2, 5x5) blocks (36 positions each).
  WinogradInputFn input4;
  WinogradOutputFn output4;
  WinogradInputFn input25;
  WinogradOutputFn output25;
  // U from the plain kernels for one row panel of `mr` output channels and `count` input channels (WinogradSource):
  // src [count][r * r][mr], U_xi's values at u + xi * xi_stride, each input channel's mr values contiguous.
  // kind: 2 = F(2x2, 3x3), 4 = F(4x4, 3x3), 25 = F(2x2, 5x5).
  WinogradWeightFn weights;
};
// The distance in floats between consecutive position matrices (V_xi, M_xi, a chunk's U_xi) of `floats` each:
// rounded up to 16 and one cache line beyond, so the transforms' 16 or 36 streams do not all fall in the same L1
// set (ResNet-152's layer3: 256 channels x 32 tiles is exactly 32 KiB, a multiple of the 4 KiB set stride; one
// thread, profile, two alternating runs: its 35 layer3 3x3s 31.4-31.6 -> 30.5-30.9 ms, the other 3x3s 1-7 %
// faster).
inline int64_t winograd_matrix_stride(int64_t floats) { return (floats + 15) / 16 * 16 + 16; }
// Floats of scratch either transform needs for a block of this width.
int64_t winograd_transform_scratch(const WinogradBlock& b);
// The transforms of the active ISA.
WinogradTransforms winograd_transforms();
WinogradTransforms winograd_transforms_scalar();
WinogradTransforms winograd_transforms_avx2();
WinogradTransforms winograd_transforms_avx512();

// BF16 weights with Cin <= 1024 (U packed as one K block) run their own driver (conv2d_winograd_bf16.cpp):
// V converted to bfloat16 pairs once per block, then the 16 products for 14 output channels at a time, output-
// transformed while those products are in cache (no [16, Cout, tiles] FP32 buffer). winograd_forward sends them
// there; the same sums as the sgemm_packed_a path, so the same output. On by default; OMNILOC_WINOGRAD_BF16_DIRECT=0
// in the environment, or set_winograd_bf16_direct(false), keeps the GEMM path (the A/B switch).
bool winograd_bf16_direct_enabled();
void set_winograd_bf16_direct(bool enabled);
bool winograd_bf16_direct_supports(const std::vector<PackedA>& u);
// Hardswish and SiLU run on each output channel's rows of a block right after its output transform.
void winograd_forward_bf16(const ConvGeometry& g, const float* x, const std::vector<PackedA>& u, const float* bias,
                           float* y, ConvActivation act, const float* residual, const WinogradTransforms& transforms);

}  // namespace omniloc::kernels
