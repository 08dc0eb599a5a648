// The INT8 linear layer's driver (linear_int8.h): quantising the weights once, the shared rows driver
// (linear_rows.h), then scale and bias.
#include "engine/kernels/linear_int8.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/linear_rows.h"
#include "engine/threading.h"

namespace omniloc::kernels {

namespace {
bool int8_from_environment() {
  const char* v = std::getenv("OMNILOC_LINEAR_INT8");
  return v && (std::strcmp(v, "1") == 0 || std::strcmp(v, "on") == 0 || std::strcmp(v, "true") == 0);
}
std::atomic<bool> int8_enabled{int8_from_environment()};
}  // namespace

bool linear_int8_enabled() { return int8_enabled.load(); }
void set_linear_int8(bool enabled) { int8_enabled.store(enabled); }

LinearWeightsInt8::LinearWeightsInt8(const float* w, int64_t out_features, int64_t in_features)
    : out_(out_features), in_(in_features) {
  if (out_features < 0 || in_features <= 0)
    throw std::invalid_argument("LinearWeightsInt8: bad shape [" + std::to_string(out_features) + ", " +
                                std::to_string(in_features) + "]");
  q_.resize(static_cast<size_t>(out_features * in_features));
  scales_.resize(static_cast<size_t>(out_features));
  for (int64_t j = 0; j < out_features; ++j) {
    const float* row = w + j * in_features;
    float peak = 0.0f;
    for (int64_t k = 0; k < in_features; ++k) peak = std::max(peak, std::fabs(row[k]));
    if (!std::isfinite(peak))
      throw std::invalid_argument("LinearWeightsInt8: row " + std::to_string(j) + " has a non-finite weight");
    const float scale = peak / 127.0f;
    scales_[static_cast<size_t>(j)] = scale;
    for (int64_t k = 0; k < in_features; ++k) {
      const float v = scale > 0.0f ? std::round(row[k] / scale) : 0.0f;
      q_[static_cast<size_t>(j * in_features + k)] = static_cast<int8_t>(std::clamp(v, -127.0f, 127.0f));
    }
  }
}

namespace linear_int8_detail {

void plain_rows(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const float* x, int64_t batch, float* y,
                int64_t ldy) {
  for (int64_t j = j0; j < j1; ++j)
    for (int64_t b = 0; b < batch; ++b) {
      float acc = 0;
      for (int64_t k = 0; k < in; ++k) acc += x[b * in + k] * static_cast<float>(q[j * in + k]);
      y[b * ldy + j] = acc;
    }
}

}  // namespace linear_int8_detail

void linear_forward_int8(const LinearWeightsInt8& w, const float* x, int64_t batch, const float* bias, float* y) {
  using namespace linear_int8_detail;
  if (w.empty()) throw std::invalid_argument("linear_forward_int8: no weights");
  if (batch < 0) throw std::invalid_argument("linear_forward_int8: negative batch");
  const int64_t out = w.out_features(), in = w.in_features();
  const Isa isa = active_isa();
  const RowsFn rows = isa == Isa::Avx512 ? avx512_rows() : isa == Isa::Avx2 ? avx2_rows() : plain_rows;
  linear_rows_detail::run_rows(rows, w.data(), out, in, w.bytes(), x, batch, y);
  const float* scales = w.scales();
  for (int64_t b = 0; b < batch; ++b)
    for (int64_t j = 0; j < out; ++j) y[b * out + j] = y[b * out + j] * scales[j] + (bias ? bias[j] : 0.0f);
}

}  // namespace omniloc::kernels
