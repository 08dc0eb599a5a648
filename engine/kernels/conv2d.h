// 2-D convolution kernels on raw NCHW float buffers (the ops layer, engine/ops/conv2d.cpp, wraps them in
// tensors and autograd). docs/convolution.md says which algorithm each shape takes and why.
//
//   kernels::ConvGeometry g{.batch = 1, .in_channels = 64, .in_h = 32, .in_w = 128, .out_channels = 64,
//                           .kernel_h = 3, .kernel_w = 3, .pad_h = 1, .pad_w = 1};
//   kernels::conv2d_forward(g, x, w, bias_or_null, y);       // y [N, Cout, Ho, Wo]
//   kernels::conv2d_backward_input(g, grad_y, w, grad_x);    // grad_x [N, Cin, H, W]    (overwritten)
//   kernels::conv2d_backward_weight(g, x, grad_y, grad_w);   // grad_w [Cout, Cin/G, Kh, Kw] (overwritten)
//   kernels::conv2d_backward_bias(g, grad_y, grad_b);        // grad_b [Cout]            (overwritten)
//
// Weights are torch's [Cout, Cin/G, Kh, Kw]. Every entry point takes an optional algorithm so tests and
// benchmarks can run each fast path against the scalar reference (conv2d_reference.h); Auto picks by shape.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "engine/kernels/gemm.h"
#include "engine/kernels/winograd_source.h"

namespace omniloc::kernels {

struct ConvGeometry {
  int64_t batch = 1, in_channels = 1, in_h = 1, in_w = 1;
  int64_t out_channels = 1, kernel_h = 1, kernel_w = 1;
  int64_t stride_h = 1, stride_w = 1;
  int64_t pad_h = 0, pad_w = 0;
  int64_t dilation_h = 1, dilation_w = 1;
  int64_t groups = 1;

  int64_t out_h() const { return (in_h + 2 * pad_h - dilation_h * (kernel_h - 1) - 1) / stride_h + 1; }
  int64_t out_w() const { return (in_w + 2 * pad_w - dilation_w * (kernel_w - 1) - 1) / stride_w + 1; }
  int64_t in_per_group() const { return in_channels / groups; }
  int64_t out_per_group() const { return out_channels / groups; }
  int64_t kernel_area() const { return kernel_h * kernel_w; }
  // Multiply-accumulates of one forward pass (the benchmark's 2 * MACs / time convention).
  int64_t macs() const {
    return batch * out_channels * out_h() * out_w() * in_per_group() * kernel_area();
  }
  bool is_depthwise() const { return groups == in_channels && out_channels == in_channels && groups > 1; }
  bool is_pointwise() const {
    return kernel_h == 1 && kernel_w == 1 && stride_h == 1 && stride_w == 1 && pad_h == 0 && pad_w == 0 &&
           groups == 1;
  }
  // Throws std::invalid_argument naming the bad field unless every size is positive, the channels divide by
  // the groups and the output is at least 1x1.
  void validate() const;
  std::string to_string() const;  // "N=1 Cin=64 32x128 -> Cout=64 k3x3 s1x1 p1x1 d1x1 g1"
};

enum class ConvAlgorithm {
  Auto,        // choose_conv_algorithm()
  Reference,   // conv2d_reference.h, the plain loops
  Pointwise,   // 1x1 stride 1: Y[Cout, HW] = W[Cout, Cin] x X[Cin, HW] per image, straight into sgemm
  Im2colGemm,  // per image and group: im2col panel, then one sgemm (any shape)
  Depthwise,   // direct kernel vectorised along W (groups == Cin == Cout)
  Grouped,     // direct kernels for few channels per group (ResNeXt), any shape, forward and backward
  Winograd,    // F(2x2, 3x3) for 3x3 stride-1 kernels (conv2d_winograd.h); forward only, backward = Im2colGemm
};
const char* conv_algorithm_name(ConvAlgorithm a);
// The algorithm Auto chooses for this shape: the direct, pointwise or GEMM kernels (conv2d_forward and
// conv2d_backward_input then take Winograd where conv_winograd_training() says so).
ConvAlgorithm choose_conv_algorithm(const ConvGeometry& g);
// Whether pack_conv_weights may choose Winograd for the inference path (in the packing precision). On by default;
// OMNILOC_WINOGRAD=0 in the environment, or set_conv_winograd(false), keeps the im2col GEMM (16/9 less
// memory for the 3x3 weights). Takes effect for weights packed afterwards.
bool conv_winograd_enabled();
void set_conv_winograd(bool enabled);
// Memory-lean Winograd (FP32, inference): pack_conv_weights keeps the plain kernels (WinogradSource) and the
// forward makes U from them at each call instead of holding U (16/9 to 4x the 3x3 weights), and 3x3 layers
// with at least kLeanGemmMinInChannels input channels take the im2col GEMM (their maps are small: on
// ResNet-152's 4x16 layer4, U made at each call cost more than the GEMM). ResNet-152's peak RSS 1.70x -> 1.20x
// its weights, about 7 % slower (docs/performance.md). Off by default; OMNILOC_WINOGRAD_LEAN=1, `--winograd
// lean` or set_conv_winograd_lean(true). Takes effect for weights packed afterwards; BF16 keeps packed U.
bool conv_winograd_lean();
void set_conv_winograd_lean(bool lean);
constexpr int64_t kLeanGemmMinInChannels = 512;
// Winograd F(2x2, 3x3) in training: conv2d_forward, conv2d_backward_input and conv2d_backward_weight with Auto
// run the 3x3, stride-1 layers with 16 to 511 input and at least 16 output channels (ResNet's bottleneck 3x3s,
// EfficientNetV2's fused-MBConv 3x3s) through it: the forward with U made from the current weights at each call,
// the input gradient as the forward convolution of grad_y with the kernels flipped and Cin, Cout swapped, the
// weight gradient as 16 GEMMs in the transform domain (winograd_backward_weight; it makes no U, so it also takes
// 512 input channels and up, where the wide 3x3s of the other passes stay on the GEMM). F(2x2) only: exact on small
// integers like the GEMM, its rounding below the GEMM's (conv2d_winograd.h). On by default (with
// conv_winograd_enabled()); OMNILOC_WINOGRAD_TRAINING=0, or set_conv_winograd_training(false), keeps the im2col
// GEMM. docs/training.md has the measurements.
bool conv_winograd_training();
void set_conv_winograd_training(bool enabled);
// True if `a` can run this shape (Reference, Im2colGemm and Auto run any shape).
bool conv_algorithm_supports(ConvAlgorithm a, const ConvGeometry& g);

// Activation applied after the bias (and residual) while the output is in cache (inference). Relu = max(0, v),
// Hardswish = v * relu6(v + 3) / 6, both in the element-wise ops' operation order (bit for bit the same);
// Silu = v / (1 + exp(-v)) with the element-wise ops' vector exp (silu_simd.h: bit for bit ops::silu's vector
// lanes, within a few ulp of the scalar reference).
// The direct kernels (depthwise, pointwise) and the GEMM's epilogue apply Relu in registers; the direct kernels
// Hardswish and Silu too, the BF16 GEMM's store Silu; the other algorithms apply them in a pass over each
// image's output right after it is written (Winograd: over the whole output).
enum class ConvActivation : int { None, Relu, Hardswish, Silu };
const char* conv_activation_name(ConvActivation a);

void conv2d_forward(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y,
                    ConvAlgorithm algo = ConvAlgorithm::Auto, ConvActivation act = ConvActivation::None);
// Inference with the weights packed once (at load, or on the first eval-mode call) instead of on every call:
// for the GEMM-based algorithms (Pointwise, Im2colGemm) one PackedA per group, and the im2col panel gathered
// straight into the GEMM's B panels; for Winograd (3x3 stride 1, at least 16 channels in and out) the 16
// transformed weight matrices. Depthwise and Grouped run their direct kernels on the plain weights, so
// they pack nothing. The packing depends only on the kernel, stride, padding, groups and channels, not on
// the input's size. Pointwise convolutions with few input channels keep a plain copy of the weights for the
// direct kernel (conv2d_pointwise.h) instead.
struct PackedConvWeights {
  ConvAlgorithm algorithm = ConvAlgorithm::Auto;  // what pack_conv_weights chose; Auto = nothing packed yet
  std::vector<PackedA> groups;                   // GEMM-based algorithms only
  std::vector<PackedA> winograd;                 // Winograd, U held: the 16 or 36 U_xi [Cout, Cin]
  WinogradSource winograd_source;                // Winograd in lean mode (FP32): the kernels U is made from
  // Pointwise with few input channels (pointwise_direct_pays, conv2d_pointwise.h): the plain [Cout, Cin]
  // weights for the direct kernel, which reads them in place (no panels).
  std::vector<float> pointwise_direct;
  // A 3-channel stem on the direct grouped kernel (inference): its plain weights, so the layer may release its own.
  std::vector<float> stem_direct;
  // A strided layer rewritten as a 3x3 stride-1 one on its input rearranged space-to-depth (AlexNet's stem,
  // conv2d_space_to_depth.h): that layer's own packing, which holds its weights.
  std::shared_ptr<const PackedConvWeights> space_to_depth;
  int64_t out_channels = 0, in_per_group = 0, kernel_h = 0, kernel_w = 0;  // the weights' [Cout, Cin/G, Kh, Kw]
  bool empty() const { return algorithm == ConvAlgorithm::Auto; }
  // True when the packed panels are all the forward pass needs: the plain weights may then be released.
  bool holds_weights() const {
    return !groups.empty() || !winograd.empty() || !winograd_source.empty() || !pointwise_direct.empty() ||
           !stem_direct.empty() || space_to_depth != nullptr;
  }
};
PackedConvWeights pack_conv_weights(const ConvGeometry& g, const float* w);
// As conv2d_forward with Auto. `w`, the plain weights, is needed by the direct kernels; when
// packed.holds_weights() it may be null (a single output pixel then runs the GEMV over the panels,
// sgemv_packed_panels, instead of the one over the plain weights).
// `residual` (null, or [N, Cout, Ho, Wo] like y, not aliasing it) is added before the activation.
void conv2d_forward_packed(const ConvGeometry& g, const float* x, const PackedConvWeights& packed, const float* w,
                           const float* bias, float* y, ConvActivation act = ConvActivation::None,
                           const float* residual = nullptr);

void conv2d_backward_input(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x,
                           ConvAlgorithm algo = ConvAlgorithm::Auto);
void conv2d_backward_weight(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w,
                            ConvAlgorithm algo = ConvAlgorithm::Auto);
void conv2d_backward_bias(const ConvGeometry& g, const float* grad_y, float* grad_b);

}  // namespace omniloc::kernels
