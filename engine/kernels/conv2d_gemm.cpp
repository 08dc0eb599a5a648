// The GEMM-based convolutions of the training path (Pointwise, Im2colGemm; Winograd's gradients too): per image
// and group, an im2col panel (none for 1x1 stride 1) and one sgemm. Inference with packed weights is
// conv2d_forward_packed in conv2d.cpp.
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
}  // namespace

// Bias and activation ride in the GEMM's epilogue, applied while each output tile is still in registers.
void conv2d_gemm_forward(const ConvGeometry& g, const float* x, const float* w, const float* bias, ConvActivation act,
                         float* y) {
  const int64_t hw_out = g.out_h() * g.out_w(), in_plane = g.in_h * g.in_w;
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), k = cin_g * g.kernel_area();
  const bool direct = needs_no_panel(g);
  Storage col(direct ? 0 : static_cast<size_t>(k * hw_out));
  for (int64_t n = 0; n < g.batch; ++n)
    for (int64_t grp = 0; grp < g.groups; ++grp) {
      const float* xg = x + (n * g.in_channels + grp * cin_g) * in_plane;
      const float* panel = xg;
      if (!direct) {
        im2col(g, xg, col.data());
        panel = col.data();
      }
      // Y_g [Cout_g, HoWo] = act(W_g [Cout_g, K] x panel [K, HoWo] + bias_g)
      GemmEpilogue epilogue;
      epilogue.row_bias = bias ? bias + grp * cout_g : nullptr;
      epilogue.activation = act == ConvActivation::Relu ? GemmActivation::Relu : GemmActivation::None;
      sgemm(GemmShape{cout_g, hw_out, k, false, false, k, hw_out, hw_out}, 1.0f, w + grp * cout_g * k, panel, 0.0f,
            y + (n * g.out_channels + grp * cout_g) * hw_out, epilogue);
    }
}

void conv2d_gemm_backward_input(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x) {
  const int64_t hw_out = g.out_h() * g.out_w(), in_plane = g.in_h * g.in_w;
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), k = cin_g * g.kernel_area();
  const bool direct = needs_no_panel(g);
  Storage col(direct ? 0 : static_cast<size_t>(k * hw_out));
  if (!direct) std::memset(grad_x, 0, sizeof(float) * g.batch * g.in_channels * in_plane);
  for (int64_t n = 0; n < g.batch; ++n)
    for (int64_t grp = 0; grp < g.groups; ++grp) {
      float* gx = grad_x + (n * g.in_channels + grp * cin_g) * in_plane;
      // panel [K, HoWo] = W_g^T x grad_Y_g   (W_g is stored [Cout_g, K], so op(A) = A^T with lda = K)
      sgemm(GemmShape{k, hw_out, cout_g, true, false, k, hw_out, hw_out}, 1.0f, w + grp * cout_g * k,
            grad_y + (n * g.out_channels + grp * cout_g) * hw_out, 0.0f, direct ? gx : col.data());
      if (!direct) col2im_add(g, col.data(), gx);
    }
}

void conv2d_gemm_backward_weight(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w) {
  const int64_t hw_out = g.out_h() * g.out_w(), in_plane = g.in_h * g.in_w;
  const int64_t cin_g = g.in_per_group(), cout_g = g.out_per_group(), k = cin_g * g.kernel_area();
  const bool direct = needs_no_panel(g);
  Storage col(direct ? 0 : static_cast<size_t>(k * hw_out));
  for (int64_t n = 0; n < g.batch; ++n)
    for (int64_t grp = 0; grp < g.groups; ++grp) {
      const float* xg = x + (n * g.in_channels + grp * cin_g) * in_plane;
      const float* panel = xg;
      if (!direct) {
        im2col(g, xg, col.data());
        panel = col.data();
      }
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
