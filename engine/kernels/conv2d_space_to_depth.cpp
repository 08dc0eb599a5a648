// The space-to-depth rewrite of a strided convolution (conv2d_space_to_depth.h): its geometry, weights and input.
#include "engine/kernels/conv2d_space_to_depth.h"

#include <omp.h>

#include <atomic>
#include <cstring>

#include "engine/env_switch.h"
#include "engine/threading.h"

namespace omniloc::kernels {

namespace {
std::atomic<bool> space_to_depth_enabled{env_switch("OMNILOC_SPACE_TO_DEPTH", true)};

constexpr int64_t kTaps = 3;  // the rewritten kernel's side
}  // namespace

bool conv_space_to_depth_enabled() { return space_to_depth_enabled.load(); }
void set_conv_space_to_depth(bool enabled) { space_to_depth_enabled.store(enabled); }

bool space_to_depth_supports(const ConvGeometry& g) {
  const int64_t s = g.stride_h;
  return g.groups == 1 && s >= 2 && g.stride_w == s && g.dilation_h == 1 && g.dilation_w == 1 &&
         g.kernel_h == g.kernel_w && (g.kernel_h + s - 1) / s == kTaps && g.in_channels * s * s >= 16 &&
         g.out_channels >= 16;
}

ConvGeometry space_to_depth_geometry(const ConvGeometry& g) {
  const int64_t s = g.stride_h;
  ConvGeometry r;
  r.batch = g.batch;
  r.in_channels = g.in_channels * s * s;
  r.in_h = g.out_h() + kTaps - 1;
  r.in_w = g.out_w() + kTaps - 1;
  r.out_channels = g.out_channels;
  r.kernel_h = r.kernel_w = kTaps;
  return r;
}

std::vector<float> space_to_depth_weights(const ConvGeometry& g, const float* w) {
  const int64_t s = g.stride_h, cin2 = g.in_channels * s * s, k = g.kernel_h;
  std::vector<float> w2(static_cast<size_t>(g.out_channels * cin2 * kTaps * kTaps), 0.0f);
  for (int64_t o = 0; o < g.out_channels; ++o)
    for (int64_t c = 0; c < g.in_channels; ++c)
      for (int64_t kh = 0; kh < k; ++kh)
        for (int64_t kw = 0; kw < k; ++kw) {
          const int64_t c2 = (c * s + kh % s) * s + kw % s;
          w2[static_cast<size_t>(((o * cin2 + c2) * kTaps + kh / s) * kTaps + kw / s)] =
              w[((o * g.in_channels + c) * k + kh) * k + kw];
        }
  return w2;
}

void space_to_depth_input(const ConvGeometry& g, const float* x, float* x2) {
  const ConvGeometry r = space_to_depth_geometry(g);
  const int64_t s = g.stride_h, planes = g.batch * r.in_channels, plane2 = r.in_h * r.in_w;
  // 48 planes of 33 x 129 for AlexNet's stem (0.8 MB): worth the second thread.
  const bool parallel = !omp_in_parallel() && num_threads() > 1 && planes * plane2 >= (int64_t(1) << 16);
#pragma omp parallel for schedule(static) num_threads(num_threads()) if (parallel)
  for (int64_t p = 0; p < planes; ++p) {
    const int64_t n = p / r.in_channels, c2 = p % r.in_channels;
    const int64_t c = c2 / (s * s), dr = c2 / s % s, dt = c2 % s;
    const float* src = x + (n * g.in_channels + c) * g.in_h * g.in_w;
    float* dst = x2 + p * plane2;
    // Output columns j whose input column s j + dt - pad_w lands inside x: [j0, j1).
    int64_t j0 = 0, j1 = r.in_w;
    while (j0 < r.in_w && s * j0 + dt - g.pad_w < 0) ++j0;
    while (j1 > j0 && s * (j1 - 1) + dt - g.pad_w >= g.in_w) --j1;
    for (int64_t i = 0; i < r.in_h; ++i) {
      float* out = dst + i * r.in_w;
      const int64_t ih = s * i + dr - g.pad_h;
      if (ih < 0 || ih >= g.in_h) {
        std::memset(out, 0, static_cast<size_t>(r.in_w) * sizeof(float));
        continue;
      }
      const float* row = src + ih * g.in_w;
      const int64_t shift = dt - g.pad_w;  // column j reads row[s j + shift]
      for (int64_t j = 0; j < j0; ++j) out[j] = 0.0f;
      for (int64_t j = j0; j < j1; ++j) out[j] = row[s * j + shift];
      for (int64_t j = j1; j < r.in_w; ++j) out[j] = 0.0f;
    }
  }
}

}  // namespace omniloc::kernels
