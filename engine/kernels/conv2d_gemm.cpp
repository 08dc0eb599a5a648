// The GEMM-based convolutions of the training path (Pointwise, Im2colGemm; Winograd's gradients too): per image
// and group, an im2col panel (none for 1x1 stride 1) and one sgemm. The gradients of layers with few output
// pixels per image instead run one sgemm per group over the whole batch (gathered, see below). Inference with
// packed weights is conv2d_forward_packed in conv2d.cpp.
#include "engine/kernels/conv2d_gemm.h"

#include <omp.h>

#include <cstring>

#include "engine/kernels/conv2d_im2col.h"
#include "engine/kernels/gemm.h"
#include "engine/tensor.h"

namespace omniloc::kernels {

namespace {
// A 1x1, stride-1, unpadded kernel reads the input planes as they are: no im2col panel needed.
bool needs_no_panel(const ConvGeometry& g) {
  return g.kernel_h == 1 && g.kernel_w == 1 && g.stride_h == 1 && g.stride_w == 1 && g.pad_h == 0 && g.pad_w == 0;
}

// Image n's group grp of the input as the GEMM's [K, HoWo] operand: its planes as they are when the kernel needs no
// panel, else their im2col panel written to col.
const float* input_panel(const ConvGeometry& g, const float* x, int64_t n, int64_t grp, bool direct, float* col) {
  const float* xg = x + (n * g.in_channels + grp * g.in_per_group()) * g.in_h * g.in_w;
  if (direct) return xg;
  im2col(g, xg, col);
  return col;
}

// Below this many output pixels per image, a per-image gradient GEMM has a short side (HoWo: the reduction of
// grad_W, the columns of grad_X's panel) that keeps it far from the kernel's peak (MobileNetV3's and ResNet's
// 4x16 layers have 64). Their gradients then gather the batch side by side, [rows, N x HoWo], and run one GEMM
// per group; the copies cost rows x N x HoWo floats against GEMMs of that times the other side. At 256 pixels
// (the 8x32 maps) the per-image GEMMs already win: batch 16, two threads, ResNet-152's layer3 1x1s
// 1024 -> 256 input gradient 6.3 -> 5.3 ms and weight gradient 6.2 -> 5.9 ms, MobileNetV3-L's 112 -> 672
// 2.30 -> 1.62 and 2.35 -> 2.11 ms; the 4x16 maps split (960 -> 160 gains, 160 -> 960 loses) and stay gathered.
constexpr int64_t kGatherBelowPixels = 256;

bool gather_batch(const ConvGeometry& g) { return g.batch > 1 && g.out_h() * g.out_w() < kGatherBelowPixels; }

// One group's planes of a batch (`channels` planes of hw per image, planes first..first+rows) and the same
// planes side by side, [rows, N x hw]: Gather copies the planes into the side-by-side matrix, Scatter back (the
// direct 1x1 input gradient). Rows in parallel (each a few KiB copied per image).
enum class PlaneCopy { Gather, Scatter };
void copy_planes(PlaneCopy direction, const float* src, int64_t batch, int64_t channels, int64_t hw, int64_t first,
                 int64_t rows, float* dst) {
  const int64_t cols = batch * hw;
#pragma omp parallel for schedule(static) if (!omp_in_parallel() && rows * cols > (1 << 16))
  for (int64_t r = 0; r < rows; ++r)
    for (int64_t n = 0; n < batch; ++n) {
      const int64_t side_by_side = r * cols + n * hw, plane = (n * channels + first + r) * hw;
      if (direction == PlaneCopy::Gather) std::memcpy(dst + side_by_side, src + plane, sizeof(float) * hw);
      else std::memcpy(dst + plane, src + side_by_side, sizeof(float) * hw);
    }
}

// grad_W_g [Cout_g, K] = sum_n grad_Y_n,g x panel_n^T as one GEMM with a reduction over N x HoWo. The images'
// im2col panels are written side by side straight into the gathered matrix (its rows N x HoWo long).
void backward_weight_gathered(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w) {
  const int64_t hw = g.out_h() * g.out_w(), cols = g.batch * hw, in_plane = g.in_h * g.in_w;
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), k = cin_g * g.kernel_area();
  const bool direct = needs_no_panel(g);
  Storage panels(static_cast<size_t>(k * cols)), grads(static_cast<size_t>(cout_g * cols));
  for (int64_t grp = 0; grp < g.groups; ++grp) {
    if (direct) {
      copy_planes(PlaneCopy::Gather, x, g.batch, g.in_channels, in_plane, grp * cin_g, cin_g, panels.data());
    } else {
      for (int64_t n = 0; n < g.batch; ++n)
        im2col(g, x + (n * g.in_channels + grp * cin_g) * in_plane, panels.data() + n * hw, cols);
    }
    copy_planes(PlaneCopy::Gather, grad_y, g.batch, g.out_channels, hw, grp * cout_g, cout_g, grads.data());
    sgemm(GemmShape{cout_g, k, cols, false, true, cols, cols, k}, 1.0f, grads.data(), panels.data(), 0.0f,
          grad_w + grp * cout_g * k);
  }
}

// The panels of every image at once, [K, N x HoWo] = W_g^T x grad_Y_g (gathered), then scattered per image
// (col2im reads each image's columns of the gathered matrix in place).
void backward_input_gathered(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x) {
  const int64_t hw = g.out_h() * g.out_w(), cols = g.batch * hw, in_plane = g.in_h * g.in_w;
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), k = cin_g * g.kernel_area();
  const bool direct = needs_no_panel(g);
  Storage panels(static_cast<size_t>(k * cols)), grads(static_cast<size_t>(cout_g * cols));
  if (!direct) std::memset(grad_x, 0, sizeof(float) * g.batch * g.in_channels * in_plane);
  for (int64_t grp = 0; grp < g.groups; ++grp) {
    copy_planes(PlaneCopy::Gather, grad_y, g.batch, g.out_channels, hw, grp * cout_g, cout_g, grads.data());
    sgemm(GemmShape{k, cols, cout_g, true, false, k, cols, cols}, 1.0f, w + grp * cout_g * k, grads.data(), 0.0f,
          panels.data());
    if (direct) {
      copy_planes(PlaneCopy::Scatter, panels.data(), g.batch, g.in_channels, in_plane, grp * cin_g, cin_g, grad_x);
    } else {
      for (int64_t n = 0; n < g.batch; ++n)
        col2im_add(g, panels.data() + n * hw, grad_x + (n * g.in_channels + grp * cin_g) * in_plane, cols);
    }
  }
}
}  // namespace

// Weights packed once per call for the whole batch when there is a batch to share them and the images have at
// least one micro-tile of pixels (fewer, as the SE blocks' pooled vectors, stay on sgemm's vector path): per
// image, sgemm would pack the same A again (ResNet-152's layer3 3x3s: 2.4 MB of weights, 16 times a step).
bool pack_weights_once(const ConvGeometry& g) { return g.batch > 1 && g.out_h() * g.out_w() >= 32; }

// Bias and activation ride in the GEMM's epilogue, applied while each output tile is still in registers.
void conv2d_gemm_forward(const ConvGeometry& g, const float* x, const float* w, const float* bias, ConvActivation act,
                         float* y) {
  const int64_t hw_out = g.out_h() * g.out_w(), in_plane = g.in_h * g.in_w;
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), k = cin_g * g.kernel_area();
  const bool direct = needs_no_panel(g);
  auto epilogue_of = [&](int64_t grp) {
    GemmEpilogue epilogue;
    epilogue.row_bias = bias ? bias + grp * cout_g : nullptr;
    epilogue.activation = act == ConvActivation::Relu ? GemmActivation::Relu : GemmActivation::None;
    return epilogue;
  };
  if (pack_weights_once(g)) {
    for (int64_t grp = 0; grp < g.groups; ++grp) {
      const PackAShape shape{.m = cout_g, .k = k, .trans_a = false, .lda = k};
      const int64_t floats = pack_a_floats(shape);
      Storage panels(static_cast<size_t>(floats));  // resident arena pages, not fresh ones to fault in
      const PackedA a = pack_a_into(shape, w + grp * cout_g * k, panels.data(), floats);
      const GemmEpilogue epilogue = epilogue_of(grp);
      for (int64_t n = 0; n < g.batch; ++n) {
        const float* xg = x + (n * g.in_channels + grp * cin_g) * in_plane;
        float* yg = y + (n * g.out_channels + grp * cout_g) * hw_out;
        if (direct) {
          sgemm_packed_a(a, PackedGemmShape{.n = hw_out, .trans_b = false, .ldb = hw_out, .ldc = hw_out}, 1.0f, xg,
                         0.0f, yg, epilogue);
        } else {
          // The im2col panel gathered straight into the GEMM's B panels: no column matrix.
          sgemm_packed_a(a, hw_out, Im2colPanels(g, xg), 1.0f, 0.0f, yg, hw_out, epilogue);
        }
      }
    }
    return;
  }
  Storage col(direct ? 0 : static_cast<size_t>(k * hw_out));
  for (int64_t n = 0; n < g.batch; ++n)
    for (int64_t grp = 0; grp < g.groups; ++grp) {
      const float* panel = input_panel(g, x, n, grp, direct, col.data());
      // Y_g [Cout_g, HoWo] = act(W_g [Cout_g, K] x panel [K, HoWo] + bias_g)
      sgemm(GemmShape{cout_g, hw_out, k, false, false, k, hw_out, hw_out}, 1.0f, w + grp * cout_g * k, panel, 0.0f,
            y + (n * g.out_channels + grp * cout_g) * hw_out, epilogue_of(grp));
    }
}

namespace {
// A stride-1 convolution's input gradient is itself a stride-1 convolution: of grad_y, padded by K - 1 - pad,
// with the weights' in and out channels swapped and their taps flipped. Run so, it is a forward GEMM with
// K = Cout Kh Kw (the im2col panel gathered into the B panels as in the forward), where the col2im form is a
// GEMM with K = Cout that writes a [Cin Kh Kw, HoWo] matrix (37.7 MB for a ResNet-152 layer3 3x3 at batch
// 16) only to add it back into grad_x. Maps of at least 256 output pixels (below, the per-image GEMMs are too
// narrow and the gathered form stays).
bool backward_input_as_forward(const ConvGeometry& g) {
  return g.groups == 1 && !needs_no_panel(g) && g.stride_h == 1 && g.stride_w == 1 && g.dilation_h == 1 &&
         g.dilation_w == 1 && g.pad_h <= g.kernel_h - 1 && g.pad_w <= g.kernel_w - 1 &&
         g.out_h() * g.out_w() >= 256;
}

void backward_input_transposed(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x) {
  ConvGeometry t = g;
  t.in_channels = g.out_channels, t.out_channels = g.in_channels;
  t.in_h = g.out_h(), t.in_w = g.out_w();
  t.pad_h = g.kernel_h - 1 - g.pad_h, t.pad_w = g.kernel_w - 1 - g.pad_w;
  const int64_t kh = g.kernel_h, kw = g.kernel_w, cin = g.in_channels, cout = g.out_channels;
  Storage flipped(static_cast<size_t>(cin * cout * kh * kw));  // [Cin][Cout][Kh][Kw], taps reversed
  float* wt = flipped.data();
  for (int64_t co = 0; co < cout; ++co)
    for (int64_t ci = 0; ci < cin; ++ci)
      for (int64_t a = 0; a < kh; ++a)
        for (int64_t b = 0; b < kw; ++b)
          wt[((ci * cout + co) * kh + a) * kw + b] = w[((co * cin + ci) * kh + (kh - 1 - a)) * kw + (kw - 1 - b)];
  conv2d_gemm_forward(t, grad_y, wt, nullptr, ConvActivation::None, grad_x);
}
}  // namespace

void conv2d_gemm_backward_input(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x) {
  if (backward_input_as_forward(g)) return backward_input_transposed(g, grad_y, w, grad_x);
  if (gather_batch(g)) return backward_input_gathered(g, grad_y, w, grad_x);
  const int64_t hw_out = g.out_h() * g.out_w(), in_plane = g.in_h * g.in_w;
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), k = cin_g * g.kernel_area();
  const bool direct = needs_no_panel(g);
  Storage col(direct ? 0 : static_cast<size_t>(k * hw_out));
  if (!direct) std::memset(grad_x, 0, sizeof(float) * g.batch * g.in_channels * in_plane);
  const bool packed = pack_weights_once(g);
  for (int64_t grp = 0; grp < g.groups; ++grp) {
    // op(A) = W_g^T [K, Cout_g] (W_g is stored [Cout_g, K], so trans_a with lda = K), packed once for the batch.
    const float* wg = w + grp * cout_g * k;
    const PackAShape shape{.m = k, .k = cout_g, .trans_a = true, .lda = k};
    const int64_t floats = packed ? pack_a_floats(shape) : 0;
    Storage panels(static_cast<size_t>(floats));
    const PackedA a = packed ? pack_a_into(shape, wg, panels.data(), floats) : PackedA{};
    for (int64_t n = 0; n < g.batch; ++n) {
      float* gx = grad_x + (n * g.in_channels + grp * cin_g) * in_plane;
      const float* gy = grad_y + (n * g.out_channels + grp * cout_g) * hw_out;
      float* panel = direct ? gx : col.data();  // [K, HoWo] = W_g^T x grad_Y_g
      if (packed)
        sgemm_packed_a(a, PackedGemmShape{.n = hw_out, .trans_b = false, .ldb = hw_out, .ldc = hw_out}, 1.0f, gy,
                       0.0f, panel);
      else
        sgemm(GemmShape{k, hw_out, cout_g, true, false, k, hw_out, hw_out}, 1.0f, wg, gy, 0.0f, panel);
      if (!direct) col2im_add(g, col.data(), gx);
    }
  }
}

void conv2d_gemm_backward_weight(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w) {
  if (gather_batch(g)) return backward_weight_gathered(g, x, grad_y, grad_w);
  const int64_t hw_out = g.out_h() * g.out_w();
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), k = cin_g * g.kernel_area();
  const bool direct = needs_no_panel(g);
  Storage col(direct ? 0 : static_cast<size_t>(k * hw_out));
  for (int64_t n = 0; n < g.batch; ++n)
    for (int64_t grp = 0; grp < g.groups; ++grp) {
      const float* panel = input_panel(g, x, n, grp, direct, col.data());
      // grad_W_g [Cout_g, K] (+)= grad_Y_g [Cout_g, HoWo] x panel^T   (panel stored [K, HoWo]: ldb = HoWo)
      sgemm(GemmShape{cout_g, k, hw_out, false, true, hw_out, hw_out, k}, 1.0f,
            grad_y + (n * g.out_channels + grp * cout_g) * hw_out, panel, n == 0 ? 0.0f : 1.0f,
            grad_w + grp * cout_g * k);
    }
}

void conv2d_backward_bias(const ConvGeometry& g, const float* grad_y, float* grad_b) {
  g.validate();
  const int64_t hw = g.out_h() * g.out_w();
#pragma omp parallel for schedule(static) if (!omp_in_parallel() && g.batch * g.out_channels * hw > (1 << 15))
  for (int64_t oc = 0; oc < g.out_channels; ++oc) {
    float acc = 0.0f;
    for (int64_t n = 0; n < g.batch; ++n) {
      const float* row = grad_y + (n * g.out_channels + oc) * hw;
      for (int64_t i = 0; i < hw; ++i) acc += row[i];
    }
    grad_b[oc] = acc;
  }
}

}  // namespace omniloc::kernels
