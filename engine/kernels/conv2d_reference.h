// The plain convolution loops: the oracle every fast conv path is tested against (exactly, on small-integer
// inputs) and the gradient checks run on (in double). Written for clarity, not speed; kept for good.
//
// Shapes (NCHW, torch's weight layout):  x [N, Cin, H, W]   w [Cout, Cin/G, Kh, Kw]   y [N, Cout, Ho, Wo]
// Input row of output row oh and tap kh:  ih = oh * stride_h - pad_h + kh * dilation_h  (likewise columns);
// taps that land in the padding contribute zero.
#pragma once

#include <cstdint>

#include "engine/kernels/conv2d.h"

namespace omniloc::kernels {

// y = conv(x, w) + bias (bias may be null).
template <class T>
void conv2d_forward_reference(const ConvGeometry& g, const T* x, const T* w, const T* bias, T* y) {
  const int64_t ho = g.out_h(), wo = g.out_w(), cin_g = g.in_per_group(), cout_g = g.out_per_group();
  for (int64_t n = 0; n < g.batch; ++n)
    for (int64_t oc = 0; oc < g.out_channels; ++oc) {
      const int64_t grp = oc / cout_g;
      for (int64_t oh = 0; oh < ho; ++oh)
        for (int64_t ow = 0; ow < wo; ++ow) {
          T acc = bias ? bias[oc] : T(0);
          for (int64_t icg = 0; icg < cin_g; ++icg) {
            const int64_t ic = grp * cin_g + icg;
            for (int64_t kh = 0; kh < g.kernel_h; ++kh) {
              const int64_t ih = oh * g.stride_h - g.pad_h + kh * g.dilation_h;
              if (ih < 0 || ih >= g.in_h) continue;
              for (int64_t kw = 0; kw < g.kernel_w; ++kw) {
                const int64_t iw = ow * g.stride_w - g.pad_w + kw * g.dilation_w;
                if (iw < 0 || iw >= g.in_w) continue;
                acc += x[((n * g.in_channels + ic) * g.in_h + ih) * g.in_w + iw] *
                       w[((oc * cin_g + icg) * g.kernel_h + kh) * g.kernel_w + kw];
              }
            }
          }
          y[((n * g.out_channels + oc) * ho + oh) * wo + ow] = acc;
        }
    }
}

// grad_x = d loss / d x given grad_y = d loss / d y (overwritten).
template <class T>
void conv2d_backward_input_reference(const ConvGeometry& g, const T* grad_y, const T* w, T* grad_x) {
  const int64_t ho = g.out_h(), wo = g.out_w(), cin_g = g.in_per_group(), cout_g = g.out_per_group();
  for (int64_t i = 0; i < g.batch * g.in_channels * g.in_h * g.in_w; ++i) grad_x[i] = T(0);
  for (int64_t n = 0; n < g.batch; ++n)
    for (int64_t oc = 0; oc < g.out_channels; ++oc) {
      const int64_t grp = oc / cout_g;
      for (int64_t oh = 0; oh < ho; ++oh)
        for (int64_t ow = 0; ow < wo; ++ow) {
          const T gy = grad_y[((n * g.out_channels + oc) * ho + oh) * wo + ow];
          for (int64_t icg = 0; icg < cin_g; ++icg) {
            const int64_t ic = grp * cin_g + icg;
            for (int64_t kh = 0; kh < g.kernel_h; ++kh) {
              const int64_t ih = oh * g.stride_h - g.pad_h + kh * g.dilation_h;
              if (ih < 0 || ih >= g.in_h) continue;
              for (int64_t kw = 0; kw < g.kernel_w; ++kw) {
                const int64_t iw = ow * g.stride_w - g.pad_w + kw * g.dilation_w;
                if (iw < 0 || iw >= g.in_w) continue;
                grad_x[((n * g.in_channels + ic) * g.in_h + ih) * g.in_w + iw] +=
                    gy * w[((oc * cin_g + icg) * g.kernel_h + kh) * g.kernel_w + kw];
              }
            }
          }
        }
    }
}

// grad_w = d loss / d w (overwritten).
template <class T>
void conv2d_backward_weight_reference(const ConvGeometry& g, const T* x, const T* grad_y, T* grad_w) {
  const int64_t ho = g.out_h(), wo = g.out_w(), cin_g = g.in_per_group(), cout_g = g.out_per_group();
  for (int64_t oc = 0; oc < g.out_channels; ++oc) {
    const int64_t grp = oc / cout_g;
    for (int64_t icg = 0; icg < cin_g; ++icg) {
      const int64_t ic = grp * cin_g + icg;
      for (int64_t kh = 0; kh < g.kernel_h; ++kh)
        for (int64_t kw = 0; kw < g.kernel_w; ++kw) {
          T acc = T(0);
          for (int64_t n = 0; n < g.batch; ++n)
            for (int64_t oh = 0; oh < ho; ++oh) {
              const int64_t ih = oh * g.stride_h - g.pad_h + kh * g.dilation_h;
              if (ih < 0 || ih >= g.in_h) continue;
              for (int64_t ow = 0; ow < wo; ++ow) {
                const int64_t iw = ow * g.stride_w - g.pad_w + kw * g.dilation_w;
                if (iw < 0 || iw >= g.in_w) continue;
                acc += grad_y[((n * g.out_channels + oc) * ho + oh) * wo + ow] *
                       x[((n * g.in_channels + ic) * g.in_h + ih) * g.in_w + iw];
              }
            }
          grad_w[((oc * cin_g + icg) * g.kernel_h + kh) * g.kernel_w + kw] = acc;
        }
    }
  }
}

// grad_b[oc] = sum of grad_y over batch and pixels (overwritten).
template <class T>
void conv2d_backward_bias_reference(const ConvGeometry& g, const T* grad_y, T* grad_b) {
  const int64_t hw = g.out_h() * g.out_w();
  for (int64_t oc = 0; oc < g.out_channels; ++oc) {
    T acc = T(0);
    for (int64_t n = 0; n < g.batch; ++n)
      for (int64_t p = 0; p < hw; ++p) acc += grad_y[(n * g.out_channels + oc) * hw + p];
    grad_b[oc] = acc;
  }
}

}  // namespace omniloc::kernels
