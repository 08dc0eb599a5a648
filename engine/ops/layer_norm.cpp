// LayerNorm, two layouts sharing one kernel (engine/kernels/norm_reference.h), both viewed as [outer, C, inner]
// and normalised over C at every (outer, inner) position:
//   layer_norm_channels  ConvNeXt's LayerNorm2d on NCHW: [N, C, H*W]
//   layer_norm           nn.LayerNorm(C) over the last dim of [..., C]: [rows, C, 1]
//   forward   mean, var (biased) over C;  y = (x - mean) / sqrt(var + eps) * w + b;  saves mean, invstd
//   backward  gxhat = gy w;  gx = invstd (gxhat - mean_C(gxhat) - xhat mean_C(gxhat xhat));
//             gw = sum over positions of gy xhat;  gb = sum of gy
// The forward runs in float, vectorised across positions (engine/kernels/pointwise.h), when a row has at least
// one vector of positions (ConvNeXt's NCHW maps); otherwise (nn.LayerNorm over the last dim, 1x1 maps) and in
// the backward, float tensors accumulate in double. Positions run in parallel in tiles; the parameter gradients
// in parallel over channel blocks (each sum has one fixed order, so results do not depend on the thread count).
#include <algorithm>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/autograd.h"
#include "engine/kernels/norm_reference.h"
#include "engine/kernels/pointwise.h"
#include "engine/ops.h"
#include "engine/threading.h"

namespace omniloc::ops {

namespace {

// Positions per tile: enough contiguous pixels for the c-outer loops to stream, small enough for L1.
constexpr int64_t kTile = 256;
// Rows with at least this many positions take the float, vectorised forward (one AVX-512 vector).
constexpr int64_t kVectorPositions = 16;

// Positions per tile for this shape: kTile, or less when the tiles would leave threads idle (ConvNeXt-L's
// stage-3 maps are 8x32 = 256 positions, one kTile: on two threads one of them did the whole layer, reading
// half its input from the other core, 2.5x the one-thread time). Whole vectors, so the float forward stays
// vectorised.
int64_t positions_per_tile(const kernels::NormShape& s) {
  const int64_t threads = std::max(1, num_threads());
  if (s.outer >= 2 * threads || s.inner <= kVectorPositions) return kTile;
  const int64_t share = (s.inner * s.outer + threads - 1) / threads;
  const int64_t rounded = (share + kVectorPositions - 1) / kVectorPositions * kVectorPositions;
  return std::clamp<int64_t>(rounded, kVectorPositions, kTile);
}

void check_param(const Tensor& t, int64_t channels, const char* op, const char* what, const Shape& x_shape) {
  if (!t.defined()) return;
  if (t.dim() != 1 || t.size(0) != channels || !t.is_contiguous())
    throw std::invalid_argument(std::string(op) + ": " + what + " has shape " + shape_to_string(t.shape()) +
                                ", expected [" + std::to_string(channels) + "] for input " +
                                shape_to_string(x_shape));
}

Tensor layer_norm_impl(const char* op, const Tensor& x_in, const kernels::NormShape& s, const Tensor& weight,
                       const Tensor& bias, float eps) {
  check_param(weight, s.channels, op, "weight", x_in.shape());
  check_param(bias, s.channels, op, "bias", x_in.shape());
  const Tensor x = x_in.contiguous();
  Tensor y = Tensor::empty(x.shape());
  Tensor mean = Tensor::empty({s.outer, s.inner});
  Tensor invstd = Tensor::empty({s.outer, s.inner});
  const float* w = weight.defined() ? weight.data() : nullptr;
  const float* b = bias.defined() ? bias.data() : nullptr;

  // ---- forward
  const int64_t tile = positions_per_tile(s);
  const int64_t tiles_per_row = (s.inner + tile - 1) / tile;
  const int64_t tiles = s.outer * tiles_per_row;
  {
    const float* px = x.data();
    float* py = y.data();
    float* pm = mean.data();
    float* pr = invstd.data();
    const bool vectorised = s.inner >= kVectorPositions;
#pragma omp parallel for schedule(static) num_threads(num_threads()) if (x.numel() > (1 << 15))
    for (int64_t t = 0; t < tiles; ++t) {
      const int64_t o = t / tiles_per_row, i0 = (t % tiles_per_row) * tile;
      if (vectorised)
        kernels::layer_norm_tile_forward_float(s, px, w, b, eps, o, i0, std::min(s.inner, i0 + tile), py, pm, pr);
      else
        kernels::layer_norm_tile_forward<float, double>(s, px, w, b, eps, o, i0, std::min(s.inner, i0 + tile), py,
                                                        pm, pr);
    }
  }

  // ---- backward
  if (any_requires_grad({&x, &weight, &bias})) {
    record_op(op, {x, weight, bias}, y, [x, weight, bias, mean, invstd, s, tile, tiles_per_row](const Tensor& g) {
      const Tensor gy = g.contiguous();
      const float* px = x.data();
      const float* pg = gy.data();
      const float* w = weight.defined() ? weight.data() : nullptr;
      if (x.requires_grad()) {
        Tensor gx = Tensor::empty(x.shape());
        float* pgx = gx.data();
        const int64_t tiles = s.outer * tiles_per_row;
#pragma omp parallel for schedule(static) num_threads(num_threads()) if (x.numel() > (1 << 15))
        for (int64_t t = 0; t < tiles; ++t) {
          const int64_t o = t / tiles_per_row, i0 = (t % tiles_per_row) * tile;
          kernels::layer_norm_tile_backward_input<float, double>(s, px, w, mean.data(), invstd.data(), pg, o, i0,
                                                                 std::min(s.inner, i0 + tile), pgx);
        }
        accumulate_grad(x, gx);
      }
      const bool want_w = weight.defined() && weight.requires_grad();
      const bool want_b = bias.defined() && bias.requires_grad();
      if (want_w || want_b) {
        std::vector<double> gw(static_cast<size_t>(s.channels)), gb(static_cast<size_t>(s.channels));
        constexpr int64_t kBlock = 16;
        const int64_t blocks = (s.channels + kBlock - 1) / kBlock;
#pragma omp parallel for schedule(static) num_threads(num_threads()) if (x.numel() > (1 << 15))
        for (int64_t k = 0; k < blocks; ++k)
          kernels::layer_norm_backward_params<float, double>(s, px, mean.data(), invstd.data(), pg, k * kBlock,
                                                             std::min(s.channels, (k + 1) * kBlock), gw.data(),
                                                             gb.data());
        Tensor tw = Tensor::empty({s.channels}), tb = Tensor::empty({s.channels});
        for (int64_t c = 0; c < s.channels; ++c) {
          tw.data()[c] = static_cast<float>(gw[c]);
          tb.data()[c] = static_cast<float>(gb[c]);
        }
        if (want_w) accumulate_grad(weight, tw);
        if (want_b) accumulate_grad(bias, tb);
      }
    });
  }
  return y;
}

}  // namespace

Tensor layer_norm_channels(const Tensor& x, const Tensor& weight, const Tensor& bias, float eps) {
  if (x.dim() != 4)
    throw std::invalid_argument("layer_norm_channels: expected [N, C, H, W], got " + shape_to_string(x.shape()));
  const kernels::NormShape s{x.size(0), x.size(1), x.size(2) * x.size(3)};
  return layer_norm_impl("layer_norm_channels", x, s, weight, bias, eps);
}

Tensor layer_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, float eps) {
  if (x.dim() < 1 || x.size(-1) == 0)
    throw std::invalid_argument("layer_norm: expected [..., C] with C > 0, got " + shape_to_string(x.shape()));
  const int64_t C = x.size(-1);
  const kernels::NormShape s{x.numel() / C, C, 1};
  return layer_norm_impl("layer_norm", x, s, weight, bias, eps);
}

}  // namespace omniloc::ops
