// The depthwise backward kernels (grad input, grad weight), written against the thin vector type V and the
// padded, phase-split planes of conv2d_depthwise_impl.h (same rules: instantiated per ISA in conv2d_depthwise.cpp,
// conv2d_depthwise_avx2.cpp and conv2d_depthwise_avx512.cpp, after that header; no std:: templates). Kept apart
// from the forward so the training path and the inference path can change independently.
#pragma once

#include "engine/kernels/conv2d_depthwise_impl.h"

namespace omniloc::kernels::depthwise_detail {

// grad_x of one plane: scatter every tap into the padded scratch (the same layout read backwards, so every
// update is a contiguous vector read-modify-write), then copy the interior out.
template <class V>
void backward_input(const ConvGeometry& g, const float* grad_y, const float* w, float* grad_x) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  const PaddedLayout l = padded_layout<V>(g);
  const int64_t planes = g.batch * g.in_channels, c_n = g.in_channels;
  const int64_t ho = g.out_h(), wo = g.out_w(), taps = g.kernel_area();
  const int64_t wo_vec = (wo + W - 1) / W * W;
#pragma omp parallel if (!omp_in_parallel() && planes > 1)
  {
    Buffer<V> scratch(l.size());
    Buffer<V> gy_row(wo_vec);
#pragma omp for schedule(static)
    for (int64_t p = 0; p < planes; ++p) {
      const float* wc = w + (p % c_n) * taps;
      float* s = scratch.data;
      std::memset(s, 0, sizeof(float) * l.size());
      for (int64_t oh = 0; oh < ho; ++oh) {
        // A zero-padded copy of the grad_y row, so the last vector never reads past the plane.
        std::memcpy(gy_row.data, grad_y + (p * ho + oh) * wo, sizeof(float) * wo);
        for (int64_t kh = 0; kh < g.kernel_h; ++kh) {
          float* row = s + (oh * g.stride_h + kh * g.dilation_h) * l.row_len();
          for (int64_t kw = 0; kw < g.kernel_w; ++kw) {
            const int64_t q = kw * g.dilation_w;
            float* dst = row + (q % l.phases) * l.phase_len + q / l.phases;
            const R wv = V::set1(wc[kh * g.kernel_w + kw]);
            for (int64_t ow = 0; ow < wo_vec; ow += W)
              V::storeu(dst + ow, V::fmadd(wv, V::loadu(gy_row.data + ow), V::loadu(dst + ow)));
          }
        }
      }
      copy_out_padded<V>(g, l, s, grad_x + p * g.in_h * g.in_w);
    }
  }
}

// grad_w[c] = sum over images and pixels of grad_y * shifted x; threads over channels so every sum has one
// owner (deterministic, no atomics).
template <class V>
void backward_weight(const ConvGeometry& g, const float* x, const float* grad_y, float* grad_w) {
  using R = typename V::reg;
  constexpr int64_t W = V::width;
  const PaddedLayout l = padded_layout<V>(g);
  const int64_t c_n = g.in_channels, ho = g.out_h(), wo = g.out_w(), taps = g.kernel_area();
  const int64_t wo_vec = (wo + W - 1) / W * W;
#pragma omp parallel if (!omp_in_parallel() && c_n > 1)
  {
    Buffer<V> scratch(l.size());
    Buffer<V> gy(ho * wo_vec);
    Buffer<V> acc(taps * W);  // one vector of partial sums per tap
#pragma omp for schedule(static)
    for (int64_t c = 0; c < c_n; ++c) {
      std::memset(acc.data, 0, sizeof(float) * taps * W);
      for (int64_t n = 0; n < g.batch; ++n) {
        const int64_t p = n * c_n + c;
        fill_padded<V>(g, l, x + p * g.in_h * g.in_w, scratch.data);
        for (int64_t oh = 0; oh < ho; ++oh)
          std::memcpy(gy.data + oh * wo_vec, grad_y + (p * ho + oh) * wo, sizeof(float) * wo);
        for (int64_t kh = 0; kh < g.kernel_h; ++kh)
          for (int64_t kw = 0; kw < g.kernel_w; ++kw) {
            const int64_t q = kw * g.dilation_w;
            const int64_t off = kh * g.dilation_h * l.row_len() + (q % l.phases) * l.phase_len + q / l.phases;
            float* acc_t = acc.data + (kh * g.kernel_w + kw) * W;
            R a = V::loadu(acc_t);
            for (int64_t oh = 0; oh < ho; ++oh) {
              const float* src = scratch.data + oh * g.stride_h * l.row_len() + off;
              const float* gr = gy.data + oh * wo_vec;
              for (int64_t ow = 0; ow < wo_vec; ow += W) a = V::fmadd(V::loadu(gr + ow), V::loadu(src + ow), a);
            }
            V::storeu(acc_t, a);
          }
      }
      for (int64_t t = 0; t < taps; ++t) grad_w[c * taps + t] = V::hsum(V::loadu(acc.data + t * W));
    }
  }
}

}  // namespace omniloc::kernels::depthwise_detail
