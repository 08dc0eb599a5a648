// The INT8 linear layer's driver (linear_int8.h): quantising the weights once and the inputs at each call, the
// shared rows driver (linear_rows.h), then scale and bias; and the plain loops every ISA's rows are tested against.
#include "engine/kernels/linear_int8.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "engine/env_switch.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/linear_rows.h"
#include "engine/kernels/scratch_buffer.h"
#include "engine/threading.h"

namespace omniloc::kernels {

namespace {
std::atomic<bool> int8_enabled{env_switch("OMNILOC_LINEAR_INT8", false)};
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

void quantise_inputs(const float* x, int64_t batch, int64_t in, int8_t* p, float* t, int32_t* offset) {
  const int64_t padded = (in + kInputGroup - 1) / kInputGroup * kInputGroup, groups = padded / kInputGroup;
  for (int64_t b = 0; b < batch; ++b) {
    const float* xb = x + b * in;
    int8_t* pb = p + b * padded;
    for (int64_t g = 0; g < groups; ++g) {
      const int64_t k0 = g * kInputGroup, k1 = std::min(in, k0 + kInputGroup);
      float peak = 0.0f;
      bool finite = true;  // each value, since std::max passes a NaN over
      for (int64_t k = k0; k < k1; ++k) {
        const float a = std::fabs(xb[k]);
        finite = finite && std::isfinite(a);
        peak = std::max(peak, a);
      }
      // A non-finite input: NaN through the scale, its group's products 0.
      const float scale = finite ? peak / 127.0f : std::numeric_limits<float>::quiet_NaN();
      t[b * groups + g] = scale;
      for (int64_t k = k0; k < k0 + kInputGroup; ++k) {
        const float v = k < k1 && scale > 0.0f ? std::nearbyint(xb[k] / scale) : 0.0f;  // ties to even
        pb[k] = static_cast<int8_t>(std::clamp(v, -127.0f, 127.0f));
      }
    }
    for (int64_t l = 0; l < padded / 4; ++l)
      offset[b * (padded / 4) + l] = -128 * (pb[4 * l] + pb[4 * l + 1] + pb[4 * l + 2] + pb[4 * l + 3]);
  }
}

void plain_rows(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const QuantisedInputs& x, int64_t batch, float* y,
                int64_t ldy) {
  const int64_t groups = x.padded / kInputGroup;
  for (int64_t j = j0; j < j1; ++j)
    for (int64_t b = 0; b < batch; ++b) {
      float acc = 0.0f;
      for (int64_t g = 0; g < groups; ++g) {
        int32_t dot = 0;
        for (int64_t k = g * kInputGroup; k < std::min(in, (g + 1) * kInputGroup); ++k)
          dot += int32_t(q[j * in + k]) * x.p[b * x.padded + k];
        acc += static_cast<float>(dot) * x.t[b * groups + g];
      }
      y[b * ldy + j] = acc;
    }
}

QuantiseFn quantise_for(Isa isa) { return isa == Isa::Avx512 ? avx512_quantise() : quantise_inputs; }

}  // namespace linear_int8_detail

void linear_forward_int8(const LinearWeightsInt8& w, const float* x, int64_t batch, const float* bias, float* y) {
  using namespace linear_int8_detail;
  using linear_rows_detail::kLinearMaxBatch;
  if (w.empty()) throw std::invalid_argument("linear_forward_int8: no weights");
  if (batch < 0) throw std::invalid_argument("linear_forward_int8: negative batch");
  const int64_t out = w.out_features(), in = w.in_features();
  const int64_t padded = (in + kInputGroup - 1) / kInputGroup * kInputGroup;
  const Isa isa = active_isa();
  const RowsFn rows = isa == Isa::Avx512 && cpu_features().avx512_vnni ? avx512_vnni_rows()
                      : isa != Isa::Scalar                              ? avx2_rows()
                                                                        : plain_rows;
  // One group of images' quantised inputs, kept across calls (no allocation per image once warm).
  static thread_local BasicScratchBuffer<int8_t> p_buffer;
  static thread_local BasicScratchBuffer<float> t_buffer;
  static thread_local BasicScratchBuffer<int32_t> offset_buffer;
  int8_t* p = p_buffer.get(kLinearMaxBatch * padded);
  float* t = t_buffer.get(kLinearMaxBatch * padded / kInputGroup);
  int32_t* offset = offset_buffer.get(kLinearMaxBatch * padded / 4);
  const QuantiseFn quantise = quantise_for(isa);
  const auto inputs = [&](int64_t b0, int64_t images) {
    quantise(x + b0 * in, images, in, p, t, offset);
    return QuantisedInputs{p, t, offset, padded};
  };
  linear_rows_detail::run_rows(rows, w.data(), out, in, w.bytes(), inputs, batch, y);
  const float* scales = w.scales();
  for (int64_t b = 0; b < batch; ++b)
    for (int64_t j = 0; j < out; ++j) y[b * out + j] = y[b * out + j] * scales[j] + (bias ? bias[j] : 0.0f);
}

}  // namespace omniloc::kernels
