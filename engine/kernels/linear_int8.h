// A linear layer with its weights quantised to INT8 for inference (weight-only): y[b][j] = scale[j] *
// sum_k x[b][k] * q[j][k] + bias[j], with q [out, in] int8 and one FP32 scale per output row, x, the sums and y in
// FP32. At batch 1 a linear layer is bound by reading its weights (AlexNet's three: 218 MB in FP32, 109 MB in
// BF16, 55 MB here, per query), so a quarter of the bytes is about a quarter of the time; each weight row is read
// once per call and used for every image of the batch.
//
// Quantisation, per output row j, symmetric: scale[j] = max_k |W[j][k]| / 127 and q[j][k] = W[j][k] / scale[j]
// rounded to nearest (ties away from zero), so |W - scale * q| <= scale / 2 = max |W[j]| / 254 for every
// weight; an all-zero row has scale 0 and q 0. Only the weights: the activations stay FP32 (no calibration, and
// the sums are exact products of the rounded weights with the inputs up to FP32 rounding).
//
// Opt in (kernels::set_linear_int8, the CLI's --linear-weights int8, OMNILOC_LINEAR_INT8=1): a quantised network's
// outputs are within the bound above of the FP32 ones, not equal to them. The convolutions are not affected.
#pragma once

#include <cstdint>
#include <vector>

namespace omniloc::kernels {

// Whether inference Linear layers run on INT8 weights (layers/linear.cpp); off unless OMNILOC_LINEAR_INT8=1.
bool linear_int8_enabled();
void set_linear_int8(bool enabled);

// The weights, quantised and kept: [out, in] int8 and [out] scales.
class LinearWeightsInt8 {
 public:
  LinearWeightsInt8() = default;
  LinearWeightsInt8(const float* w, int64_t out_features, int64_t in_features);
  int64_t out_features() const { return out_; }
  int64_t in_features() const { return in_; }
  bool empty() const { return q_.empty(); }
  const int8_t* data() const { return q_.data(); }
  const float* scales() const { return scales_.data(); }
  int64_t bytes() const { return static_cast<int64_t>(q_.size() + scales_.size() * sizeof(float)); }

 private:
  std::vector<int8_t> q_;
  std::vector<float> scales_;
  int64_t out_ = 0, in_ = 0;
};

// y [batch, out] = x [batch, in] (scale * q)^T + bias (bias may be null); threads over the outputs when big enough.
void linear_forward_int8(const LinearWeightsInt8& w, const float* x, int64_t batch, const float* bias, float* y);

namespace linear_int8_detail {
// Raw sums for outputs [j0, j1) of images [0, batch) (batch <= linear_rows_detail::kLinearMaxBatch), before the
// scale: y[b * ldy + j] = sum_k x[b][k] q[j][k].
using RowsFn = void (*)(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const float* x, int64_t batch,
                        float* y, int64_t ldy);
RowsFn avx512_rows();
RowsFn avx2_rows();
// The plain loops (the scalar ISA's rows and the tests' oracle): each sum in k order.
void plain_rows(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const float* x, int64_t batch, float* y,
                int64_t ldy);
}  // namespace linear_int8_detail

}  // namespace omniloc::kernels
