// im2col / col2im for one image and one group: the panel that turns a k x k convolution into one GEMM.
//
//   col [Cin_g * Kh * Kw, Ho * Wo], row r = (c * Kh + kh) * Kw + kw, column oh * Wo + ow,
//   col[r][oh * Wo + ow] = x[c][oh * stride_h - pad_h + kh * dilation_h][ow * stride_w - pad_w + kw * dilation_w]
//   (zero where that lands in the padding).
// Then  Y_g[Cout_g, HoWo] = W_g[Cout_g, Cin_g*Kh*Kw] x col  (forward),
//       col = W_g^T x grad_Y_g, then col2im   (grad input),
//       grad_W_g += grad_Y_g x col^T          (grad weight).
#pragma once

#include <cstdint>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/gemm.h"

namespace omniloc::kernels {

// x points at channel 0 of the group in one image ([Cin_g, H, W] contiguous planes). col_ld is the distance
// between col's rows (Ho * Wo when 0): a wider row puts the images of a batch side by side in one matrix.
void im2col(const ConvGeometry& g, const float* x, float* col, int64_t col_ld = 0);
// grad_x += col scattered back (the adjoint of im2col); grad_x points like x above, col_ld as for im2col.
void col2im_add(const ConvGeometry& g, const float* col, float* grad_x, int64_t col_ld = 0);

// The same panel for one image and group, gathered on demand straight into the GEMM's B panels (the
// BPanelSource contract of gemm.h): the forward pass then never writes the [K, HoWo] matrix.
class Im2colPanels : public BPanelSource {
 public:
  Im2colPanels(const ConvGeometry& g, const float* x) : g_(g), x_(x) {}
  void pack(int64_t p0, int64_t kc, int64_t j0, int64_t cols, int nr, float* dst) const override;

 private:
  ConvGeometry g_;
  const float* x_;
};

}  // namespace omniloc::kernels
