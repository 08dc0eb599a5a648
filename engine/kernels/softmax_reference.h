// Softmax, log-softmax and cross-entropy over the last dimension, one row at a time, templated on T (float for
// the ops, double for the gradient checks). Rows are shifted by their maximum, so no exp overflows.
#pragma once

#include <cmath>
#include <cstdint>

namespace omniloc::kernels {

// y = exp(x - max) / sum exp(x - max); the sum accumulates in Acc.
template <class T, class Acc = T>
void softmax_row(const T* x, int64_t n, T* y) {
  T mx = x[0];
  for (int64_t i = 1; i < n; ++i) mx = x[i] > mx ? x[i] : mx;
  Acc sum = Acc(0);
  for (int64_t i = 0; i < n; ++i) {
    y[i] = std::exp(x[i] - mx);
    sum += Acc(y[i]);
  }
  const Acc inv = Acc(1) / sum;
  for (int64_t i = 0; i < n; ++i) y[i] = T(Acc(y[i]) * inv);
}

// gx = y * (gy - sum(gy * y))
template <class T, class Acc = T>
void softmax_row_backward(const T* y, const T* gy, int64_t n, T* gx) {
  Acc dot = Acc(0);
  for (int64_t i = 0; i < n; ++i) dot += Acc(gy[i]) * Acc(y[i]);
  for (int64_t i = 0; i < n; ++i) gx[i] = T(Acc(y[i]) * (Acc(gy[i]) - dot));
}

// y = x - max - log(sum exp(x - max))
template <class T, class Acc = T>
void log_softmax_row(const T* x, int64_t n, T* y) {
  T mx = x[0];
  for (int64_t i = 1; i < n; ++i) mx = x[i] > mx ? x[i] : mx;
  Acc sum = Acc(0);
  for (int64_t i = 0; i < n; ++i) sum += Acc(std::exp(x[i] - mx));
  const Acc shift = Acc(mx) + std::log(sum);
  for (int64_t i = 0; i < n; ++i) y[i] = T(Acc(x[i]) - shift);
}

// gx = gy - exp(y) * sum(gy)
template <class T, class Acc = T>
void log_softmax_row_backward(const T* y, const T* gy, int64_t n, T* gx) {
  Acc total = Acc(0);
  for (int64_t i = 0; i < n; ++i) total += Acc(gy[i]);
  for (int64_t i = 0; i < n; ++i) gx[i] = T(Acc(gy[i]) - std::exp(Acc(y[i])) * total);
}

// Mean over rows of -log_softmax(logits)[target]; logits [rows, n]. Also returns the per-row softmax in `prob`
// (what backward needs): d loss / d logits = (prob - onehot(target)) / rows.
template <class T, class Acc = T>
Acc cross_entropy_reference(const T* logits, const int64_t* targets, int64_t rows, int64_t n, T* prob) {
  Acc total = Acc(0);
  for (int64_t r = 0; r < rows; ++r) {
    const T* x = logits + r * n;
    T mx = x[0];
    for (int64_t i = 1; i < n; ++i) mx = x[i] > mx ? x[i] : mx;
    Acc sum = Acc(0);
    for (int64_t i = 0; i < n; ++i) sum += std::exp(Acc(x[i]) - Acc(mx));
    const Acc log_sum = Acc(mx) + std::log(sum);
    total += log_sum - Acc(x[targets[r]]);
    for (int64_t i = 0; i < n; ++i) prob[r * n + i] = T(std::exp(Acc(x[i]) - log_sum));
  }
  return total / Acc(rows);
}

template <class T>
void cross_entropy_backward_reference(const T* prob, const int64_t* targets, int64_t rows, int64_t n, T grad_loss,
                                      T* gx) {
  const T k = grad_loss / T(rows);
  for (int64_t r = 0; r < rows; ++r)
    for (int64_t i = 0; i < n; ++i) gx[r * n + i] = k * (prob[r * n + i] - (i == targets[r] ? T(1) : T(0)));
}

}  // namespace omniloc::kernels
