// BatchNorm and LayerNorm kernels: one definition of the math, templated on the value type T and the
// accumulator type Acc (float ops accumulate in double; the gradient checks run everything in double).
//
// Both norms see the tensor as [outer, C, inner]:
//   BatchNorm  [N, C, H*W] : statistics per channel c over (n, i)          -> functions take one channel c
//   LayerNorm  [N, C, H*W] : statistics per position (o, i) over c         -> functions take (o, [i0, i1))
//              ([rows, C, 1] for nn.LayerNorm over the last dim)
// Variances are biased (divide by the count), eps inside the sqrt: xhat = (x - mean) / sqrt(var + eps).
// Each function is a unit of work the ops run in parallel; the *_reference wrappers at the end loop over all
// units and are the plain oracle.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace omniloc::kernels {

struct NormShape {
  int64_t outer = 1, channels = 1, inner = 1;
};

// ======================================= BatchNorm (per channel c) ========================================

// Batch statistics of channel c: mean and biased variance over outer x inner. Two passes in Acc.
template <class T, class Acc>
void batch_norm_channel_stats(const NormShape& s, const T* x, int64_t c, Acc* mean, Acc* var_biased) {
  const int64_t count = s.outer * s.inner;
  Acc sum = Acc(0);
  for (int64_t o = 0; o < s.outer; ++o) {
    const T* row = x + (o * s.channels + c) * s.inner;
    for (int64_t i = 0; i < s.inner; ++i) sum += Acc(row[i]);
  }
  const Acc m = sum / Acc(count);
  Acc sq = Acc(0);
  for (int64_t o = 0; o < s.outer; ++o) {
    const T* row = x + (o * s.channels + c) * s.inner;
    for (int64_t i = 0; i < s.inner; ++i) {
      const Acc d = Acc(row[i]) - m;
      sq += d * d;
    }
  }
  *mean = m;
  *var_biased = sq / Acc(count);
}

// y = (x - mean) * invstd * w + b on channel c, written as x * scale + shift (scale = w * invstd).
template <class T, class Acc>
void batch_norm_channel_apply(const NormShape& s, const T* x, int64_t c, Acc mean, Acc invstd, Acc w, Acc b, T* y) {
  const T scale = T(w * invstd);
  const T shift = T(b - mean * w * invstd);
  for (int64_t o = 0; o < s.outer; ++o) {
    const int64_t base = (o * s.channels + c) * s.inner;
    for (int64_t i = 0; i < s.inner; ++i) y[base + i] = x[base + i] * scale + shift;
  }
}

// Backward of channel c. With `through_stats` (training) the mean and invstd are functions of x:
//   gb = sum gy,  gw = sum gy * xhat,  gx = w * invstd * (gy - gb / n - xhat * gw / n);
// without (eval, running statistics are constants): gx = gy * w * invstd.
// gx may be null (x needs no gradient); gw / gb receive the sums (the caller accumulates them).
template <class T, class Acc>
void batch_norm_channel_backward(const NormShape& s, const T* x, const T* gy, int64_t c, Acc mean, Acc invstd, Acc w,
                                 bool through_stats, T* gx, Acc* gw, Acc* gb) {
  Acc sum_gy = Acc(0), sum_gy_xhat = Acc(0);
  for (int64_t o = 0; o < s.outer; ++o) {
    const int64_t base = (o * s.channels + c) * s.inner;
    for (int64_t i = 0; i < s.inner; ++i) {
      const Acc g = Acc(gy[base + i]);
      sum_gy += g;
      sum_gy_xhat += g * (Acc(x[base + i]) - mean) * invstd;
    }
  }
  *gw = sum_gy_xhat;
  *gb = sum_gy;
  if (!gx) return;
  const Acc n = Acc(s.outer * s.inner);
  const Acc k = w * invstd;
  const Acc mean_gy = through_stats ? sum_gy / n : Acc(0);
  const Acc mean_gy_xhat = through_stats ? sum_gy_xhat / n : Acc(0);
  for (int64_t o = 0; o < s.outer; ++o) {
    const int64_t base = (o * s.channels + c) * s.inner;
    for (int64_t i = 0; i < s.inner; ++i) {
      const Acc xhat = (Acc(x[base + i]) - mean) * invstd;
      gx[base + i] = T(k * (Acc(gy[base + i]) - mean_gy - xhat * mean_gy_xhat));
    }
  }
}

// ================================== LayerNorm (per position, over C) ======================================

// Normalises positions [i0, i1) of row o over C; saves mean and invstd per position ([outer, inner]).
// Loops run c outer, positions inner, so the strided NCHW case reads contiguous pixel runs.
template <class T, class Acc>
void layer_norm_tile_forward(const NormShape& s, const T* x, const T* w, const T* b, Acc eps, int64_t o, int64_t i0,
                             int64_t i1, T* y, T* mean_out, T* invstd_out) {
  // Positions are independent: take them in chunks whose accumulators live on the stack (no allocation per
  // call: inference calls this per image, e.g. ConvNeXt's classifier LayerNorm on 1x1 maps).
  constexpr int64_t kChunk = 64;
  for (int64_t p0 = i0; p0 < i1; p0 += kChunk) {
    const int64_t len = std::min(kChunk, i1 - p0);
    Acc mean[kChunk] = {}, var[kChunk] = {};
    const T* xo = x + o * s.channels * s.inner;
    for (int64_t c = 0; c < s.channels; ++c)
      for (int64_t i = 0; i < len; ++i) mean[i] += Acc(xo[c * s.inner + p0 + i]);
    for (int64_t i = 0; i < len; ++i) mean[i] /= Acc(s.channels);
    for (int64_t c = 0; c < s.channels; ++c)
      for (int64_t i = 0; i < len; ++i) {
        const Acc d = Acc(xo[c * s.inner + p0 + i]) - mean[i];
        var[i] += d * d;
      }
    for (int64_t i = 0; i < len; ++i) var[i] = Acc(1) / std::sqrt(var[i] / Acc(s.channels) + eps);  // now invstd
    T* yo = y + o * s.channels * s.inner;
    for (int64_t c = 0; c < s.channels; ++c) {
      const Acc wc = w ? Acc(w[c]) : Acc(1), bc = b ? Acc(b[c]) : Acc(0);
      for (int64_t i = 0; i < len; ++i) {
        const int64_t k = c * s.inner + p0 + i;
        yo[k] = T((Acc(xo[k]) - mean[i]) * var[i] * wc + bc);
      }
    }
    for (int64_t i = 0; i < len; ++i) {
      mean_out[o * s.inner + p0 + i] = T(mean[i]);
      invstd_out[o * s.inner + p0 + i] = T(var[i]);
    }
  }
}

// gx for positions [i0, i1) of row o:  gxhat = gy * w;  gx = invstd * (gxhat - mean_c(gxhat) - xhat *
// mean_c(gxhat * xhat)).
template <class T, class Acc>
void layer_norm_tile_backward_input(const NormShape& s, const T* x, const T* w, const T* mean, const T* invstd,
                                    const T* gy, int64_t o, int64_t i0, int64_t i1, T* gx) {
  const int64_t len = i1 - i0;
  std::vector<Acc> m1(static_cast<size_t>(len), Acc(0)), m2(static_cast<size_t>(len), Acc(0));
  const int64_t base = o * s.channels * s.inner;
  const T* mo = mean + o * s.inner + i0;
  const T* ro = invstd + o * s.inner + i0;
  for (int64_t c = 0; c < s.channels; ++c) {
    const Acc wc = w ? Acc(w[c]) : Acc(1);
    for (int64_t i = 0; i < len; ++i) {
      const int64_t k = base + c * s.inner + i0 + i;
      const Acc g = Acc(gy[k]) * wc;
      m1[i] += g;
      m2[i] += g * (Acc(x[k]) - Acc(mo[i])) * Acc(ro[i]);
    }
  }
  for (int64_t i = 0; i < len; ++i) {
    m1[i] /= Acc(s.channels);
    m2[i] /= Acc(s.channels);
  }
  for (int64_t c = 0; c < s.channels; ++c) {
    const Acc wc = w ? Acc(w[c]) : Acc(1);
    for (int64_t i = 0; i < len; ++i) {
      const int64_t k = base + c * s.inner + i0 + i;
      const Acc xhat = (Acc(x[k]) - Acc(mo[i])) * Acc(ro[i]);
      gx[k] = T(Acc(ro[i]) * (Acc(gy[k]) * wc - m1[i] - xhat * m2[i]));
    }
  }
}

// gw[c] = sum over positions of gy * xhat, gb[c] = sum of gy, for channels [c0, c1).
template <class T, class Acc>
void layer_norm_backward_params(const NormShape& s, const T* x, const T* mean, const T* invstd, const T* gy,
                                int64_t c0, int64_t c1, Acc* gw, Acc* gb) {
  for (int64_t c = c0; c < c1; ++c) {
    gw[c] = Acc(0);
    gb[c] = Acc(0);
  }
  for (int64_t o = 0; o < s.outer; ++o)
    for (int64_t c = c0; c < c1; ++c) {
      const int64_t base = (o * s.channels + c) * s.inner;
      Acc sw = Acc(0), sb = Acc(0);
      for (int64_t i = 0; i < s.inner; ++i) {
        const Acc g = Acc(gy[base + i]);
        sw += g * (Acc(x[base + i]) - Acc(mean[o * s.inner + i])) * Acc(invstd[o * s.inner + i]);
        sb += g;
      }
      gw[c] += sw;
      gb[c] += sb;
    }
}

// ============================== whole-tensor references (the plain oracle) ================================

template <class T>
struct BatchNormReferenceResult {
  std::vector<T> y, mean, var_biased, invstd;
};

// Training-mode forward with batch statistics (eval: pass the running mean and var as `mean_in` / `var_in`).
template <class T>
BatchNormReferenceResult<T> batch_norm_reference(const NormShape& s, const T* x, const T* w, const T* b, T eps,
                                                 const T* mean_in = nullptr, const T* var_in = nullptr) {
  BatchNormReferenceResult<T> r;
  r.y.resize(static_cast<size_t>(s.outer * s.channels * s.inner));
  r.mean.resize(static_cast<size_t>(s.channels));
  r.var_biased.resize(static_cast<size_t>(s.channels));
  r.invstd.resize(static_cast<size_t>(s.channels));
  for (int64_t c = 0; c < s.channels; ++c) {
    T m, v;
    if (mean_in) {
      m = mean_in[c];
      v = var_in[c];
    } else {
      batch_norm_channel_stats<T, T>(s, x, c, &m, &v);
    }
    r.mean[c] = m;
    r.var_biased[c] = v;
    r.invstd[c] = T(1) / std::sqrt(v + eps);
    batch_norm_channel_apply<T, T>(s, x, c, m, r.invstd[c], w ? w[c] : T(1), b ? b[c] : T(0), r.y.data());
  }
  return r;
}

template <class T>
void batch_norm_backward_reference(const NormShape& s, const T* x, const T* w, const T* mean, const T* invstd,
                                   bool through_stats, const T* gy, T* gx, T* gw, T* gb) {
  for (int64_t c = 0; c < s.channels; ++c)
    batch_norm_channel_backward<T, T>(s, x, gy, c, mean[c], invstd[c], w ? w[c] : T(1), through_stats, gx, &gw[c],
                                      &gb[c]);
}

template <class T>
void layer_norm_reference(const NormShape& s, const T* x, const T* w, const T* b, T eps, T* y, T* mean, T* invstd) {
  for (int64_t o = 0; o < s.outer; ++o) layer_norm_tile_forward<T, T>(s, x, w, b, eps, o, 0, s.inner, y, mean, invstd);
}

template <class T>
void layer_norm_backward_reference(const NormShape& s, const T* x, const T* w, const T* mean, const T* invstd,
                                   const T* gy, T* gx, T* gw, T* gb) {
  for (int64_t o = 0; o < s.outer; ++o)
    layer_norm_tile_backward_input<T, T>(s, x, w, mean, invstd, gy, o, 0, s.inner, gx);
  layer_norm_backward_params<T, T>(s, x, mean, invstd, gy, 0, s.channels, gw, gb);
}

}  // namespace omniloc::kernels
