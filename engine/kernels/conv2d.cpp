// Convolution dispatch: picks the algorithm for a shape and runs it: the packed inference path here, the
// training-path GEMM convolutions in conv2d_gemm.cpp, the direct depthwise and grouped kernels in
// conv2d_depthwise*.cpp, Winograd in conv2d_winograd*.cpp. docs/convolution.md has the measurements behind the choices.
#include "engine/kernels/conv2d.h"

#include <omp.h>

#include <atomic>
#include <sstream>
#include <stdexcept>

#include "engine/env_switch.h"
#include "engine/kernels/conv2d_depthwise.h"
#include "engine/kernels/conv2d_gemm.h"
#include "engine/kernels/conv2d_im2col.h"
#include "engine/kernels/conv2d_pointwise.h"
#include "engine/kernels/conv2d_pointwise_activation.h"
#include "engine/kernels/conv2d_reference.h"
#include "engine/kernels/conv2d_space_to_depth.h"
#include "engine/kernels/conv2d_winograd.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/pointwise.h"
#include "engine/kernels/scratch_buffer.h"
#include "engine/tensor.h"

namespace omniloc::kernels {

// ---- geometry ---------------------------------------------------------------------------------------------

std::string ConvGeometry::to_string() const {
  std::ostringstream os;
  os << "N=" << batch << " Cin=" << in_channels << " " << in_h << "x" << in_w << " -> Cout=" << out_channels
     << " k" << kernel_h << "x" << kernel_w << " s" << stride_h << "x" << stride_w << " p" << pad_h << "x" << pad_w
     << " d" << dilation_h << "x" << dilation_w << " g" << groups;
  return os.str();
}

void ConvGeometry::validate() const {
  auto fail = [&](const std::string& why) { throw std::invalid_argument("conv2d: " + why + " (" + to_string() + ")"); };
  if (batch < 1 || in_channels < 1 || in_h < 1 || in_w < 1 || out_channels < 1) fail("sizes must be positive");
  if (kernel_h < 1 || kernel_w < 1) fail("kernel size must be positive");
  if (stride_h < 1 || stride_w < 1) fail("stride must be positive");
  if (dilation_h < 1 || dilation_w < 1) fail("dilation must be positive");
  if (pad_h < 0 || pad_w < 0) fail("padding must be non-negative");
  if (groups < 1 || in_channels % groups || out_channels % groups)
    fail("groups must divide both the input and the output channels");
  if (in_h + 2 * pad_h < dilation_h * (kernel_h - 1) + 1 || in_w + 2 * pad_w < dilation_w * (kernel_w - 1) + 1)
    fail("the (dilated) kernel is larger than the padded input");
}

const char* conv_algorithm_name(ConvAlgorithm a) {
  switch (a) {
    case ConvAlgorithm::Auto: return "auto";
    case ConvAlgorithm::Reference: return "reference";
    case ConvAlgorithm::Pointwise: return "pointwise";
    case ConvAlgorithm::Im2colGemm: return "im2col_gemm";
    case ConvAlgorithm::Depthwise: return "depthwise";
    case ConvAlgorithm::Grouped: return "grouped";
    case ConvAlgorithm::Winograd: return "winograd";
  }
  return "?";
}

const char* conv_activation_name(ConvActivation a) {
  switch (a) {
    case ConvActivation::None: return "none";
    case ConvActivation::Relu: return "relu";
    case ConvActivation::Hardswish: return "hardswish";
    case ConvActivation::Silu: return "silu";
  }
  return "?";
}

ConvAlgorithm choose_conv_algorithm(const ConvGeometry& g) {
  if (g.is_depthwise()) return ConvAlgorithm::Depthwise;
  if (g.is_pointwise()) return ConvAlgorithm::Pointwise;
  // Per-group GEMMs with M = Cout/G rows waste most of the GEMM tile; up to 32 channels per group the direct
  // kernel wins (docs/convolution.md).
  if (g.groups > 1 && g.out_per_group() <= 32 && g.in_per_group() <= 32) return ConvAlgorithm::Grouped;
  return ConvAlgorithm::Im2colGemm;
}

bool conv_algorithm_supports(ConvAlgorithm a, const ConvGeometry& g) {
  switch (a) {
    case ConvAlgorithm::Auto:
    case ConvAlgorithm::Reference:
    case ConvAlgorithm::Im2colGemm:
    case ConvAlgorithm::Grouped: return true;
    case ConvAlgorithm::Pointwise: return g.is_pointwise();
    case ConvAlgorithm::Depthwise: return g.is_depthwise();
    case ConvAlgorithm::Winograd: return winograd_supports(g);
  }
  return false;
}

namespace {
std::atomic<bool> winograd_enabled{env_switch("OMNILOC_WINOGRAD", true)};
std::atomic<bool> winograd_lean{env_switch("OMNILOC_WINOGRAD_LEAN", false)};
std::atomic<bool> winograd_training{env_switch("OMNILOC_WINOGRAD_TRAINING", true)};

// Winograd's 16 GEMMs have K = Cin and M = Cout: with fewer than 16 channels they cannot fill the
// micro-kernel's tile, and the im2col GEMM (K = 9 Cin) is faster.
bool winograd_pays(const ConvGeometry& g) {
  return winograd_supports(g) && g.in_channels >= 16 && g.out_channels >= 16;
}
}  // namespace

// A stem like MobileNetV3's (3 -> 16, 3x3 stride 2): with K = 27 and M = 16 the packed im2col GEMM spends its
// time gathering the panel; the direct grouped kernel (groups 1 is one group of 3 -> Cout) reads the input in
// place: bench_conv's features.0 rows, 1.5x (docs/convolution.md). EfficientNetV2's 3 -> 32 stem stays on the
// packed GEMM: on the grouped kernel (SiLU in its store) it took 0.49 against 0.40 ms in the network's profile
// on one thread, 0.39-0.41 against 0.29-0.31 on two (session 12). Inference only (pack_conv_weights): training keeps
// choose_conv_algorithm's GEMM.
namespace {
bool stem_direct_pays(const ConvGeometry& g) {
  return g.groups == 1 && g.in_channels <= 3 && g.out_channels <= 16 && !g.is_pointwise();
}
}  // namespace

bool conv_winograd_enabled() { return winograd_enabled.load(); }
void set_conv_winograd(bool enabled) { winograd_enabled.store(enabled); }
bool conv_winograd_lean() { return winograd_lean.load(); }
void set_conv_winograd_lean(bool lean) { winograd_lean.store(lean); }
bool conv_winograd_training() { return winograd_training.load(); }
void set_conv_winograd_training(bool enabled) { winograd_training.store(enabled); }

namespace {

ConvAlgorithm resolve(const ConvGeometry& g, ConvAlgorithm a) {
  g.validate();
  if (a == ConvAlgorithm::Auto) return choose_conv_algorithm(g);
  if (!conv_algorithm_supports(a, g))
    throw std::invalid_argument(std::string("conv2d: algorithm ") + conv_algorithm_name(a) +
                                " cannot run " + g.to_string());
  return a;
}

// Auto on the unpacked entry points (training): Winograd F(2x2, 3x3) where it pays and is switched on, U made
// from the kernels inside the driver (the lean driver's WinogradSource: packing all of U first cost more than the
// GEMM it saves, 12 ms for a 256 x 256 layer whose batch-16 GEMM takes 14). Not from kLeanGemmMinInChannels input
// channels on: on their small maps (ResNet-152's layer4, 4x16) U made at each call costs what the GEMM saves.
// g already validated (resolve).
bool training_winograd_shape(const ConvGeometry& g, ConvAlgorithm requested) {
  return requested == ConvAlgorithm::Auto && conv_winograd_training() && conv_winograd_enabled() && winograd_pays(g);
}
bool training_winograd(const ConvGeometry& g, ConvAlgorithm requested) {
  return training_winograd_shape(g, requested) && g.in_channels < kLeanGemmMinInChannels;
}

// The weight gradient's 16 GEMMs ([Cout, T] x [T, Cin], T the tiles) pack (Cout + Cin) T floats for Cout Cin T
// multiply-adds: below Cout Cin / (Cout + Cin) = 128 the packing and the transforms cost what the 2.25x fewer
// products save (batch 16, two threads, GEMM / Winograd: 64 -> 64 on 32x128 18.0 / 18.3 ms, 128 -> 128 on 16x64
// 15.0 / 14.6, 256 -> 256 on 8x32 15.0 / 9.6-10.2). It makes no U, so the input-channel bound of the other two
// passes does not apply: ResNet-152's layer4 512 -> 512 on 4x16 13.1 -> 8.4 ms (where the forward and the input
// gradient, making U at each call, went 14.6 -> 15.4 and 13.4 -> 16.8 ms and stay on the GEMM).
bool training_winograd_weight_gradient(const ConvGeometry& g, ConvAlgorithm requested) {
  return training_winograd_shape(g, requested) &&
         g.in_channels * g.out_channels >= 128 * (g.in_channels + g.out_channels);
}

void winograd_training_forward(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y,
                               ConvActivation act) {
  winograd_forward(g, x, winograd_prepare_source(g, w, 2), bias, y, act, nullptr);
}

// The input gradient of a 3x3 stride-1 convolution with padding p is the stride-1 convolution of grad_y, padded
// by 2 - p, with each kernel turned by 180 degrees and the channels' roles swapped: w_t[ci][co] = rot180(w[co][ci]).
ConvGeometry input_gradient_geometry(const ConvGeometry& g) {
  ConvGeometry t = g;
  t.in_channels = g.out_channels;
  t.out_channels = g.in_channels;
  t.in_h = g.out_h();
  t.in_w = g.out_w();
  t.pad_h = g.kernel_h - 1 - g.pad_h;
  t.pad_w = g.kernel_w - 1 - g.pad_w;
  return t;
}

void winograd_backward_input(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x) {
  const ConvGeometry t = input_gradient_geometry(g);
  const int64_t taps = g.kernel_area();
  // Kept between calls: a fresh 2.4 MB buffer for a 256 x 256 layer cost more in page faults than the
  // Winograd saves over the GEMM.
  static thread_local ScratchBuffer flipped_scratch;
  float* w_t = flipped_scratch.get(g.in_channels * g.out_channels * taps);
  for (int64_t co = 0; co < g.out_channels; ++co)
    for (int64_t ci = 0; ci < g.in_channels; ++ci) {
      const float* src = w + (co * g.in_channels + ci) * taps;
      float* dst = w_t + (ci * g.out_channels + co) * taps;
      for (int64_t k = 0; k < taps; ++k) dst[k] = src[taps - 1 - k];
    }
  winograd_training_forward(t, grad_y, w_t, nullptr, grad_x, ConvActivation::None);
}

DepthwiseKernels depthwise_for_active_isa() {
  switch (active_isa()) {
    case Isa::Avx512: return depthwise_kernels_avx512();
    case Isa::Avx2: return depthwise_kernels_avx2();
    case Isa::Scalar: break;
  }
  return depthwise_kernels_scalar();
}

// A 1x1, stride-1, unpadded kernel reads the input planes as they are: no im2col panel needed.
bool needs_no_panel(const ConvGeometry& g) {
  return g.kernel_h == 1 && g.kernel_w == 1 && g.stride_h == 1 && g.stride_w == 1 && g.pad_h == 0 && g.pad_w == 0;
}

// The activation as a pass over n outputs (the reference's, and the algorithms without it in their store): the
// element-wise ops' vector kernel, in place (the same results bit for bit as the fused stores).
void apply_activation(ConvActivation act, float* y, int64_t n) {
  switch (act) {
    case ConvActivation::None: return;
    case ConvActivation::Relu: unary_forward(Unary::Relu, y, y, n); return;
    case ConvActivation::Hardswish: unary_forward(Unary::Hardswish, y, y, n); return;
    case ConvActivation::Silu: unary_forward(Unary::Silu, y, y, n); return;
  }
}
void apply_activation(const ConvGeometry& g, ConvActivation act, float* y) {
  apply_activation(act, y, g.batch * g.out_channels * g.out_h() * g.out_w());
}

// What the GEMM's epilogue and the Winograd kernels apply themselves: ReLU, and in the BF16 GEMM's store SiLU
// (gemm.h: the FP32 drivers' asm store knows only ReLU); the rest runs after. (The depthwise and grouped
// kernels apply every activation in their stores.)
GemmActivation gemm_activation(ConvActivation act, Precision precision = Precision::Fp32) {
  if (act == ConvActivation::Relu) return GemmActivation::Relu;
  if (act == ConvActivation::Silu && precision == Precision::Bf16) return GemmActivation::Silu;
  return GemmActivation::None;
}
bool activation_after(ConvActivation act, Precision precision = Precision::Fp32) {
  return act != ConvActivation::None && act != ConvActivation::Relu &&
         !(act == ConvActivation::Silu && precision == Precision::Bf16);
}

}  // namespace

// ---- entry points -----------------------------------------------------------------------------------------

void conv2d_forward(const ConvGeometry& g, const float* x, const float* w, const float* bias, float* y,
                    ConvAlgorithm algo, ConvActivation act) {
  const ConvAlgorithm chosen = resolve(g, algo);
  if (training_winograd(g, algo)) return winograd_training_forward(g, x, w, bias, y, act);
  switch (chosen) {
    case ConvAlgorithm::Reference:
      conv2d_forward_reference<float>(g, x, w, bias, y);
      apply_activation(g, act, y);
      return;
    case ConvAlgorithm::Depthwise:
      depthwise_for_active_isa().forward(g, x, w, bias, y, act);
      return;
    case ConvAlgorithm::Grouped:
      depthwise_for_active_isa().grouped_forward(g, x, w, bias, y, act);
      return;
    case ConvAlgorithm::Winograd:
      winograd_forward(g, x, winograd_pack_weights(g, w), bias, y, act, nullptr);
      return;
    case ConvAlgorithm::Pointwise:
    case ConvAlgorithm::Im2colGemm:
    case ConvAlgorithm::Auto:
      // conv2d_gemm_forward (the training path's) knows ReLU only.
      conv2d_gemm_forward(g, x, w, bias, activation_after(act) ? ConvActivation::None : act, y);
      break;
  }
  if (activation_after(act)) apply_activation(g, act, y);
}

PackedConvWeights pack_conv_weights(const ConvGeometry& g, const float* w) {
  g.validate();
  PackedConvWeights p;
  p.algorithm = choose_conv_algorithm(g);
  p.out_channels = g.out_channels;
  p.in_per_group = g.in_per_group();
  p.kernel_h = g.kernel_h;
  p.kernel_w = g.kernel_w;
  if (p.algorithm == ConvAlgorithm::Im2colGemm && stem_direct_pays(g)) {
    p.algorithm = ConvAlgorithm::Grouped;  // the kernel reads the plain weights: keep a copy, nothing to pack
    p.stem_direct.assign(w, w + g.out_channels * g.in_channels * g.kernel_area());
    return p;
  }
  // AlexNet's 11x11 stride-4 stem as a 3x3 layer of 48 channels on Winograd (conv2d_space_to_depth.h).
  if (p.algorithm == ConvAlgorithm::Im2colGemm && space_to_depth_supports(g) && conv_space_to_depth_enabled() &&
      conv_winograd_enabled()) {
    const ConvGeometry g2 = space_to_depth_geometry(g);  // no map is packed: g is the packing's probe
    auto inner = std::make_shared<PackedConvWeights>(pack_conv_weights(g2, space_to_depth_weights(g, w).data()));
    if (inner->algorithm == ConvAlgorithm::Winograd && inner->holds_weights()) {
      p.space_to_depth = std::move(inner);
      return p;
    }
  }
  // F(2x2, 5x5) for AlexNet's 64 -> 192 5x5 (conv2d_winograd.h), FP32 in BF16 packing too: with U in BF16
  // its error was 20x the BF16 GEMM's (the transforms' scales are not exact in bfloat16), and in FP32 it beats
  // the BF16 im2col GEMM (two threads: 0.74-0.77 against 0.92 ms; AlexNet's pass 4.14-4.22 -> 4.01-4.05 ms with
  // --int8-linear).
  if (p.algorithm == ConvAlgorithm::Im2colGemm && winograd5_supports(g) && g.in_channels >= 16 &&
      g.out_channels >= 16 && conv_winograd_enabled() && winograd_5x5_enabled()) {
    p.algorithm = ConvAlgorithm::Winograd;
    if (conv_winograd_lean() && packing_precision() == Precision::Fp32)
      p.winograd_source = winograd_prepare_source(g, w, 2);
    else
      p.winograd = winograd_pack_weights(g, w, Precision::Fp32, 2);
    return p;
  }
  const bool lean = conv_winograd_lean() && packing_precision() == Precision::Fp32;
  if (p.algorithm == ConvAlgorithm::Im2colGemm && winograd_pays(g) && conv_winograd_enabled() &&
      !(lean && g.in_channels >= kLeanGemmMinInChannels)) {
    p.algorithm = ConvAlgorithm::Winograd;
    // F(4x4, 3x3) where the maps are large (the packing sees no map: few input channels stand for it in these
    // backbones, conv2d_winograd.h); BF16 keeps F(2x2), whose transforms its direct driver fuses.
    const bool f4 = packing_precision() == Precision::Fp32 && winograd_f4_enabled() &&
                    g.in_channels <= kWinogradF4MaxInChannels;
    if (lean)
      p.winograd_source = winograd_prepare_source(g, w, f4 ? 4 : 2);
    else
      p.winograd = winograd_pack_weights(g, w, packing_precision(), f4 ? 4 : 2);
    return p;
  }
  if (p.algorithm != ConvAlgorithm::Pointwise && p.algorithm != ConvAlgorithm::Im2colGemm) return p;
  // (In BF16 the GEMM's halved operand traffic wins, and its rounding is what that precision promises.)
  if (p.algorithm == ConvAlgorithm::Pointwise && pointwise_direct_pays(g) && packing_precision() == Precision::Fp32) {
    p.pointwise_direct.assign(w, w + g.out_channels * g.in_channels);
    return p;
  }
  const int64_t cout_g = g.out_per_group(), k = g.in_per_group() * g.kernel_area();
  for (int64_t grp = 0; grp < g.groups; ++grp)
    p.groups.push_back(
        pack_a({.m = cout_g, .k = k, .trans_a = false, .lda = k}, w + grp * cout_g * k, packing_precision()));
  return p;
}

void conv2d_forward_packed(const ConvGeometry& g, const float* x, const PackedConvWeights& packed, const float* w,
                           const float* bias, float* y, ConvActivation act, const float* residual) {
  g.validate();
  if (packed.space_to_depth) {
    if (!space_to_depth_supports(g) || packed.out_channels != g.out_channels || packed.in_per_group != g.in_channels ||
        packed.kernel_h != g.kernel_h)
      throw std::invalid_argument("conv2d_forward_packed: space-to-depth weights packed for another layer than " +
                                  g.to_string());
    const ConvGeometry g2 = space_to_depth_geometry(g);
    static thread_local ScratchBuffer rearranged;
    float* x2 = rearranged.get(g2.batch * g2.in_channels * g2.in_h * g2.in_w);
    space_to_depth_input(g, x, x2);
    return conv2d_forward_packed(g2, x2, *packed.space_to_depth, nullptr, bias, y, act, residual);
  }
  const bool stem = packed.algorithm == ConvAlgorithm::Grouped && stem_direct_pays(g) &&
                    static_cast<int64_t>(packed.stem_direct.size()) ==
                        g.out_channels * g.in_channels * g.kernel_area();
  if (stem) w = packed.stem_direct.data();  // the direct kernel below, on the packing's copy
  const ConvAlgorithm algo = stem ? ConvAlgorithm::Grouped : choose_conv_algorithm(g);
  const int64_t hw_out = g.out_h() * g.out_w(), in_plane = g.in_h * g.in_w;
  if (packed.algorithm == ConvAlgorithm::Winograd && (winograd_supports(g) || winograd5_supports(g)) &&
      (hw_out > 1 || w == nullptr)) {
    if (!packed.winograd_source.empty()) return winograd_forward(g, x, packed.winograd_source, bias, y, act, residual);
    if (!packed.winograd.empty()) return winograd_forward(g, x, packed.winograd, bias, y, act, residual);
  }
  if (algo == ConvAlgorithm::Pointwise && !packed.pointwise_direct.empty() &&
      static_cast<int64_t>(packed.pointwise_direct.size()) == g.out_channels * g.in_channels) {
    if (hw_out == 1 && residual == nullptr) {
      // The SE blocks' 1x1 convs on pooled vectors: the GEMV on the plain copy, as below.
      conv2d_forward(g, x, packed.pointwise_direct.data(), bias, y, algo, act);
      return;
    }
    pointwise_direct_forward(PointwiseDirectArgs{.batch = g.batch, .in_channels = g.in_channels,
                                                 .out_channels = g.out_channels, .pixels = hw_out, .x = x,
                                                 .w = packed.pointwise_direct.data(), .bias = bias,
                                                 .residual = residual, .y = y, .activation = act});
    return;
  }
  // A single output pixel (the SE blocks' 1x1 convs on pooled vectors) is a matrix-vector product: sgemm's
  // vector path reads the plain weights once, which beats the panels; so do the direct kernels' shapes.
  const bool packed_fits = packed.algorithm == algo && packed.holds_weights() &&
                           static_cast<int64_t>(packed.groups.size()) == g.groups;
  if (!packed_fits || (hw_out == 1 && w != nullptr)) {
    if (w == nullptr)
      throw std::invalid_argument("conv2d_forward_packed: no plain weights, and the packed ones (" +
                                  std::string(conv_algorithm_name(packed.algorithm)) + ") do not fit " +
                                  g.to_string());
    conv2d_forward(g, x, w, bias, y, algo, residual ? ConvActivation::None : act);
    if (residual) {
      const int64_t n = g.batch * g.out_channels * hw_out;
      for (int64_t i = 0; i < n; ++i) y[i] = conv_activation_detail::apply_one(act, y[i] + residual[i]);
    }
    return;
  }
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), k = cin_g * g.kernel_area();
  for (int64_t grp = 0; grp < g.groups; ++grp)
    if (packed.groups[grp].m() != cout_g || packed.groups[grp].k() != k)
      throw std::invalid_argument("conv2d_forward_packed: packed weights of another shape for " + g.to_string());
  const bool direct = needs_no_panel(g);
  for (int64_t n = 0; n < g.batch; ++n)
    for (int64_t grp = 0; grp < g.groups; ++grp) {
      const float* xg = x + (n * g.in_channels + grp * cin_g) * in_plane;
      float* yg = y + (n * g.out_channels + grp * cout_g) * hw_out;
      const Precision precision = packed.groups[grp].precision();
      GemmEpilogue epilogue;
      epilogue.row_bias = bias ? bias + grp * cout_g : nullptr;
      epilogue.activation = gemm_activation(act, precision);
      if (residual) {
        epilogue.residual = residual + (n * g.out_channels + grp * cout_g) * hw_out;
        epilogue.ldr = hw_out;
      }
      if (direct) {
        sgemm_packed_a(packed.groups[grp], PackedGemmShape{.n = hw_out, .trans_b = false, .ldb = hw_out, .ldc = hw_out},
                       1.0f, xg, 0.0f, yg, epilogue);
      } else {
        const Im2colPanels panels(g, xg);
        sgemm_packed_a(packed.groups[grp], hw_out, panels, 1.0f, 0.0f, yg, hw_out, epilogue);
      }
      if (activation_after(act, precision)) apply_activation(act, yg, cout_g * hw_out);
    }
}

void conv2d_backward_input(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x,
                           ConvAlgorithm algo) {
  // The rule of the convolution it runs: the transposed one's input channels are this layer's outputs.
  const ConvAlgorithm chosen = resolve(g, algo);
  if (training_winograd(g, algo) && training_winograd(input_gradient_geometry(g), algo))
    return winograd_backward_input(g, grad_y, w, grad_x);
  switch (chosen) {
    case ConvAlgorithm::Reference: conv2d_backward_input_reference<float>(g, grad_y, w, grad_x); return;
    case ConvAlgorithm::Depthwise: depthwise_for_active_isa().backward_input(g, grad_y, w, grad_x); return;
    case ConvAlgorithm::Grouped: depthwise_for_active_isa().grouped_backward_input(g, grad_y, w, grad_x); return;
    case ConvAlgorithm::Pointwise:
    case ConvAlgorithm::Im2colGemm:
    case ConvAlgorithm::Winograd:  // a forward algorithm: the gradients are the same products either way
    case ConvAlgorithm::Auto: conv2d_gemm_backward_input(g, grad_y, w, grad_x); return;
  }
}

void conv2d_backward_weight(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w,
                            ConvAlgorithm algo) {
  const ConvAlgorithm chosen = resolve(g, algo);
  if (training_winograd_weight_gradient(g, algo)) return winograd_backward_weight(g, x, grad_y, grad_w);
  switch (chosen) {
    case ConvAlgorithm::Reference: conv2d_backward_weight_reference<float>(g, x, grad_y, grad_w); return;
    case ConvAlgorithm::Depthwise: depthwise_for_active_isa().backward_weight(g, x, grad_y, grad_w); return;
    case ConvAlgorithm::Grouped:
      depthwise_for_active_isa().grouped_backward_weight(g, x, grad_y, grad_w);
      return;
    case ConvAlgorithm::Pointwise:
    case ConvAlgorithm::Im2colGemm:
    case ConvAlgorithm::Winograd:
    case ConvAlgorithm::Auto: conv2d_gemm_backward_weight(g, x, grad_y, grad_w); return;
  }
}

}  // namespace omniloc::kernels
