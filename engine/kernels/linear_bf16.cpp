// The BF16 linear layer's driver (linear_bf16.h): rounding the weights once, the shared rows driver
// (linear_rows.h), then the bias.
#include "engine/kernels/linear_bf16.h"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/linear_rows.h"
#include "engine/threading.h"

namespace omniloc::kernels {

LinearWeightsBf16::LinearWeightsBf16(const float* w, int64_t out_features, int64_t in_features)
    : out_(out_features), in_(in_features) {
  if (out_features < 0 || in_features <= 0)
    throw std::invalid_argument("LinearWeightsBf16: bad shape [" + std::to_string(out_features) + ", " +
                                std::to_string(in_features) + "]");
  bits_.resize(static_cast<size_t>(out_features * in_features));
  for (size_t i = 0; i < bits_.size(); ++i) bits_[i] = float_to_bf16(w[i]);
}

namespace linear_bf16_detail {

void plain_rows(const uint16_t* w, int64_t in, int64_t j0, int64_t j1, const float* x, int64_t batch, float* y,
                int64_t ldy) {
  for (int64_t j = j0; j < j1; ++j)
    for (int64_t b = 0; b < batch; ++b) {
      float acc = 0;
      for (int64_t k = 0; k < in; ++k) acc += x[b * in + k] * bf16_to_float(w[j * in + k]);
      y[b * ldy + j] = acc;
    }
}

}  // namespace linear_bf16_detail

void linear_forward_bf16(const LinearWeightsBf16& w, const float* x, int64_t batch, const float* bias, float* y) {
  using namespace linear_bf16_detail;
  if (w.empty()) throw std::invalid_argument("linear_forward_bf16: no weights");
  if (batch < 0) throw std::invalid_argument("linear_forward_bf16: negative batch");
  const int64_t out = w.out_features(), in = w.in_features();
  const RowsFn rows = active_isa() == Isa::Avx512 ? avx512_rows() : plain_rows;
  linear_rows_detail::run_rows(rows, w.data(), out, in, w.bytes(), [&](int64_t b0, int64_t) { return x + b0 * in; },
                               batch, y);
  if (bias)
    for (int64_t b = 0; b < batch; ++b)
      for (int64_t j = 0; j < out; ++j) y[b * out + j] += bias[j];
}

}  // namespace omniloc::kernels
