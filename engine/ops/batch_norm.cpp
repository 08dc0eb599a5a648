// BatchNorm over [N, C, H, W] (or [N, C]), as torch.nn.BatchNorm2d / BatchNorm1d.
//
//   forward   training: mean, var = batch statistics of each channel over (N, H, W), var biased;
//                       running_mean = (1 - momentum) running_mean + momentum mean,
//                       running_var  = (1 - momentum) running_var  + momentum var * n / (n - 1)  (unbiased)
//             eval:     mean, var = running statistics
//             y = (x - mean) / sqrt(var + eps) * weight + bias      (one per-channel affine map x * s + t)
//   backward  gb = sum gy,  gw = sum gy * xhat,  gx = w invstd (gy - gb/n - xhat gw/n) in training (the batch
//             statistics depend on x), gx = gy * w * invstd in eval.
// The math is in engine/kernels/norm_reference.h, the plain oracle. The op runs the same math through the
// blocked sums below (float within blocks, vectorised; the block sums in double), channels in parallel.
#include <algorithm>
#include <cmath>
#include <memory>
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

void check_channel_vector(const Tensor& t, int64_t channels, const char* what, const Shape& x_shape) {
  if (!t.defined()) return;
  if (t.dim() != 1 || t.size(0) != channels || !t.is_contiguous())
    throw std::invalid_argument(std::string("batch_norm: ") + what + " has shape " + shape_to_string(t.shape()) +
                                ", expected [" + std::to_string(channels) + "] for input " +
                                shape_to_string(x_shape));
}

struct SavedStats {
  std::vector<double> mean, invstd;
};

// Per-channel sums, as fast as the memory allows and nearly as exact as double: terms are summed in float
// within blocks of kSumBlock elements (`omp simd` may reassociate them, so they vectorise), the block sums in
// double. The rounding error is that of a kSumBlock-term float sum (~kSumBlock x 2^-24 relative at worst),
// not of a count-term one; the tests hold the op to the double reference with the tolerances they always had.
constexpr int64_t kSumBlock = 256;

template <class Term>
void channel_sums(const kernels::NormShape& s, int64_t c, double* sum_a, double* sum_b, Term term) {
  double a = 0, b = 0;
  for (int64_t o = 0; o < s.outer; ++o) {
    const int64_t base = (o * s.channels + c) * s.inner;
    for (int64_t i0 = 0; i0 < s.inner; i0 += kSumBlock) {
      const int64_t i1 = std::min(s.inner, i0 + kSumBlock);
      float ba = 0.0f, bb = 0.0f;
#pragma omp simd reduction(+ : ba, bb)
      for (int64_t i = base + i0; i < base + i1; ++i) term(i, ba, bb);
      a += ba;
      b += bb;
    }
  }
  *sum_a = a;
  *sum_b = b;
}

// Mean and biased variance of channel c: two passes, each about a value near the mean so that float terms stay
// small when the mean is far from 0: the first about the channel's first element x0, the second about the
// float-rounded mean mf, corrected for mean - mf: E[(x - m)^2] = E[(x - mf)^2] - (m - mf)^2.
void channel_stats_fast(const kernels::NormShape& s, const float* x, int64_t c, double* mean, double* var_biased) {
  const double count = static_cast<double>(s.outer * s.inner);
  const float x0 = x[c * s.inner];
  double sum, unused;
  channel_sums(s, c, &sum, &unused, [x, x0](int64_t i, float& a, float&) { a += x[i] - x0; });
  const double m = static_cast<double>(x0) + sum / count;
  const float mf = static_cast<float>(m);
  double sq;
  channel_sums(s, c, &sq, &unused, [x, mf](int64_t i, float& a, float&) {
    const float d = x[i] - mf;
    a += d * d;
  });
  const double shift = m - static_cast<double>(mf);
  *mean = m;
  *var_biased = std::max(0.0, sq / count - shift * shift);
}

// kernels::batch_norm_channel_backward's math: gw = sum gy xhat, gb = sum gy, and
// gx = k (gy - [mean gy] - xhat [mean gy xhat]) with k = w invstd (brackets only through the statistics),
// here as gx = k gy + B (x - mf) + C in float, with sum gy (x - mean) = sum gy (x - mf) - (mean - mf) sum gy.
// With mask.relu, gy is the gradient of the ReLU after the BatchNorm, masked row by row (kernels::batch_norm_row_*).
// With a residual (relu(bn(x) + residual)), the masked gy goes to `masked` (the residual's gradient) in the sums
// pass, and the apply pass reads it from there.
void channel_backward_fast(const kernels::NormShape& s, const float* x, const float* gy, int64_t c, double mean,
                           double invstd, double w, bool through_stats, kernels::BatchNormRowMask mask,
                           const float* residual, float* masked, float* gx, double* gw, double* gb) {
  const float mf = static_cast<float>(mean);
  const double shift = mean - static_cast<double>(mf);
  double sum_gy = 0.0, sum_gy_xc = 0.0;
  for (int64_t o = 0; o < s.outer; ++o) {
    const int64_t base = (o * s.channels + c) * s.inner;
    if (residual) mask.residual = residual + base, mask.masked = masked + base;
    double row_gy, row_gy_xc;
    kernels::batch_norm_row_sums(x + base, gy + base, s.inner, mf, mask, &row_gy, &row_gy_xc);
    sum_gy += row_gy;
    sum_gy_xc += row_gy_xc;
  }
  if (residual) gy = masked, mask = {};
  const double sum_gy_xhat = (sum_gy_xc - shift * sum_gy) * invstd;
  *gw = sum_gy_xhat;
  *gb = sum_gy;
  if (!gx) return;
  const double n = static_cast<double>(s.outer * s.inner);
  const double k = w * invstd;
  const double mean_gy = through_stats ? sum_gy / n : 0.0;
  const double mean_gy_xhat = through_stats ? sum_gy_xhat / n : 0.0;
  const double bd = -k * invstd * mean_gy_xhat;
  const float kf = static_cast<float>(k), bf = static_cast<float>(bd);
  const float cf = static_cast<float>(-k * mean_gy - bd * shift);
  for (int64_t o = 0; o < s.outer; ++o) {
    const int64_t base = (o * s.channels + c) * s.inner;
    kernels::batch_norm_row_apply(x + base, gy + base, s.inner, mf, mask, kf, bf, cf, gx + base);
  }
}

}  // namespace

namespace {

// batch_norm, and with a residual batch_norm_add_relu.
Tensor batch_norm_impl(const Tensor& x_in, const Tensor& weight, const Tensor& bias, Tensor& running_mean,
                       Tensor& running_var, const Tensor& residual_in, const BatchNormOptions& options) {
  if (x_in.dim() < 2)
    throw std::invalid_argument("batch_norm: input " + shape_to_string(x_in.shape()) + " needs at least [N, C]");
  const bool with_residual = residual_in.defined();
  if (with_residual && residual_in.shape() != x_in.shape())
    throw std::invalid_argument("batch_norm_add_relu: residual " + shape_to_string(residual_in.shape()) +
                                " for input " + shape_to_string(x_in.shape()));
  const Tensor x = x_in.contiguous();
  const Tensor residual = with_residual ? residual_in.contiguous() : Tensor();
  kernels::NormShape s;
  s.outer = x.size(0);
  s.channels = x.size(1);
  s.inner = x.numel() / std::max<int64_t>(1, s.outer * s.channels);
  const int64_t C = s.channels, count = s.outer * s.inner;
  check_channel_vector(weight, C, "weight", x.shape());
  check_channel_vector(bias, C, "bias", x.shape());
  check_channel_vector(running_mean, C, "running_mean", x.shape());
  check_channel_vector(running_var, C, "running_var", x.shape());
  if (running_mean.defined() != running_var.defined())
    throw std::invalid_argument("batch_norm: give both running_mean and running_var, or neither");
  if (!options.training && !running_mean.defined())
    throw std::invalid_argument("batch_norm: eval mode needs running statistics");
  if (options.training && count <= 1)
    throw std::invalid_argument("batch_norm: expected more than 1 value per channel when training, got input " +
                                shape_to_string(x.shape()));

  auto saved = std::make_shared<SavedStats>();
  saved->mean.resize(static_cast<size_t>(C));
  saved->invstd.resize(static_cast<size_t>(C));
  const float* w = weight.defined() ? weight.data() : nullptr;
  const float* b = bias.defined() ? bias.data() : nullptr;

  // ---- forward: statistics
  std::vector<double> var_biased(static_cast<size_t>(C));
  if (options.training) {
    const float* px = x.data();
#pragma omp parallel for schedule(static) num_threads(num_threads()) if (x.numel() > (1 << 15))
    for (int64_t c = 0; c < C; ++c)
      channel_stats_fast(s, px, c, &saved->mean[c], &var_biased[c]);
    if (running_mean.defined()) {
      float* rm = running_mean.data();
      float* rv = running_var.data();
      const double m = options.momentum;
      const double unbias = static_cast<double>(count) / static_cast<double>(count - 1);
      for (int64_t c = 0; c < C; ++c) {
        rm[c] = static_cast<float>((1.0 - m) * rm[c] + m * saved->mean[c]);
        rv[c] = static_cast<float>((1.0 - m) * rv[c] + m * var_biased[c] * unbias);
      }
    }
  } else {
    const float* rm = running_mean.data();
    const float* rv = running_var.data();
    for (int64_t c = 0; c < C; ++c) {
      saved->mean[c] = rm[c];
      var_biased[c] = rv[c];
    }
  }
  for (int64_t c = 0; c < C; ++c) saved->invstd[c] = 1.0 / std::sqrt(var_biased[c] + static_cast<double>(options.eps));

  // ---- forward: y = x * scale + shift per channel
  std::vector<float> scale(static_cast<size_t>(C)), shift(static_cast<size_t>(C));
  for (int64_t c = 0; c < C; ++c) {
    const double wc = w ? w[c] : 1.0, bc = b ? b[c] : 0.0;
    scale[c] = static_cast<float>(wc * saved->invstd[c]);
    shift[c] = static_cast<float>(bc - saved->mean[c] * wc * saved->invstd[c]);
  }
  Tensor y = Tensor::empty(x.shape());
  const bool relu = options.relu || with_residual;
  const kernels::ChannelAffineShape affine_shape{s.outer, C, s.inner, false, relu};
  if (with_residual)
    kernels::channel_affine_add_relu(affine_shape, x.data(), scale.data(), shift.data(), residual.data(), y.data());
  else
    kernels::channel_affine(affine_shape, x.data(), scale.data(), shift.data(), y.data());

  // ---- backward
  if (any_requires_grad({&x, &weight, &bias, &residual})) {
    // Kept: x (the backward's xhat comes from it and the per-channel mean / invstd), the weight's values (gx's
    // factor w invstd; a parameter, alive anyway), the residual's values (the mask) and the gradient slots; not
    // the output.
    const bool through_stats = options.training;
    const GradTarget tx(x), tw(weight), tb(bias);
    const Tensor w_values = weight.defined() ? weight.detach() : Tensor();
    const SavedTensor sx(x);
    // With a residual: its values (the ReLU's mask needs the sum) and its gradient slot.
    const SavedTensor sr = with_residual ? SavedTensor(residual) : SavedTensor();
    const GradTarget tr = with_residual ? GradTarget(residual) : GradTarget();
    // The forward's scale and shift: the ReLU's mask in the backward, and y again for a recompute.
    auto affine = std::make_shared<std::pair<std::vector<float>, std::vector<float>>>(std::move(scale), std::move(shift));
    record_op(with_residual ? "batch_norm_add_relu" : relu ? "batch_norm_relu" : "batch_norm", y,
              [sx, sr, w_values, tx, tw, tb, tr, saved, s, through_stats, relu, affine](const Tensor& g) {
      const Tensor gy = g.contiguous();
      const Tensor x = sx.values();
      const Tensor r = sr.defined() ? sr.values() : Tensor();
      const int64_t C = s.channels;
      Tensor gx = tx.requires_grad() ? Tensor::empty(x.shape()) : Tensor();
      Tensor gr = r.defined() ? Tensor::empty(x.shape()) : Tensor();  // the masked gy: the residual's gradient
      std::vector<double> gw(static_cast<size_t>(C)), gb(static_cast<size_t>(C));
      const float* px = x.data();
      const float* pg = gy.data();
      float* pgx = gx.defined() ? gx.data() : nullptr;
      const float* w = w_values.defined() ? w_values.data() : nullptr;
#pragma omp parallel for schedule(static) num_threads(num_threads()) if (x.numel() > (1 << 15))
      for (int64_t c = 0; c < C; ++c) {
        const kernels::BatchNormRowMask mask{relu, affine->first[c], affine->second[c]};
        channel_backward_fast(s, px, pg, c, saved->mean[c], saved->invstd[c], w ? w[c] : 1.0, through_stats, mask,
                              r.defined() ? r.data() : nullptr, r.defined() ? gr.data() : nullptr, pgx, &gw[c],
                              &gb[c]);
      }
      if (gx.defined()) accumulate_grad_owned(tx, std::move(gx));
      if (gr.defined()) accumulate_grad_owned(tr, std::move(gr));
      if (tw.requires_grad()) {
        Tensor t = Tensor::empty({C});
        for (int64_t c = 0; c < C; ++c) t.data()[c] = static_cast<float>(gw[c]);
        accumulate_grad_owned(tw, std::move(t));
      }
      if (tb.requires_grad()) {
        Tensor t = Tensor::empty({C});
        for (int64_t c = 0; c < C; ++c) t.data()[c] = static_cast<float>(gb[c]);
        accumulate_grad_owned(tb, std::move(t));
      }
    });
    // y is the same affine map (and ReLU) of the saved x: recomputable in one pass by whoever needs it (the
    // activation after it, the next convolution), so y itself need not be kept. A block output (with a residual)
    // is a shared recipe, made once for its readers (the next block's conv1, downsample and residual mask): each
    // recomputing it would also recompute the chain of earlier block outputs it is made from.
    register_recompute(y, sx.depth() + sr.depth() + 1, [sx, sr, affine, affine_shape](float* out) {
      const Tensor v = sx.values();
      if (sr.defined())
        kernels::channel_affine_add_relu(affine_shape, v.data(), affine->first.data(), affine->second.data(),
                                         sr.values().data(), out);
      else
        kernels::channel_affine(affine_shape, v.data(), affine->first.data(), affine->second.data(), out);
    }, /*shared=*/with_residual);
  }
  return y;
}

}  // namespace

Tensor batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, Tensor& running_mean,
                  Tensor& running_var, const BatchNormOptions& options) {
  return batch_norm_impl(x, weight, bias, running_mean, running_var, Tensor(), options);
}

Tensor batch_norm_add_relu(const Tensor& x, const Tensor& weight, const Tensor& bias, Tensor& running_mean,
                           Tensor& running_var, const Tensor& residual, const BatchNormOptions& options) {
  if (!residual.defined()) throw std::invalid_argument("batch_norm_add_relu: no residual");
  return batch_norm_impl(x, weight, bias, running_mean, running_var, residual, options);
}

}  // namespace omniloc::ops
