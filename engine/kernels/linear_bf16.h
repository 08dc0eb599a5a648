// A linear layer with its weights stored in bfloat16, for inference: y[b][j] = sum_k x[b][k] * W[j][k] + bias[j]
// with W [out, in] row-major in bfloat16 (rounded once, to nearest even) and x, the sums and y in FP32. At the
// batch sizes inference runs (1 per query, 16 when a map is built) a linear layer is bound by reading its
// weights (AlexNet's three: 218 MB in FP32 per image), so halving their bytes halves its time; each weight row is
// read once per call and used for every image of the batch.
#pragma once

#include <cstdint>
#include <vector>

namespace omniloc::kernels {

// The weights, rounded and kept: [out, in] bfloat16 bits.
class LinearWeightsBf16 {
 public:
  LinearWeightsBf16() = default;
  LinearWeightsBf16(const float* w, int64_t out_features, int64_t in_features);
  int64_t out_features() const { return out_; }
  int64_t in_features() const { return in_; }
  bool empty() const { return bits_.empty(); }
  const uint16_t* data() const { return bits_.data(); }
  int64_t bytes() const { return static_cast<int64_t>(bits_.size() * sizeof(uint16_t)); }

 private:
  std::vector<uint16_t> bits_;
  int64_t out_ = 0, in_ = 0;
};

// y [batch, out] = x [batch, in] W^T + bias (bias may be null); threads over the outputs when big enough.
void linear_forward_bf16(const LinearWeightsBf16& w, const float* x, int64_t batch, const float* bias, float* y);

namespace linear_bf16_detail {
// Raw sums for outputs [j0, j1) of images [0, batch) (batch <= linear_rows_detail::kLinearMaxBatch):
// y[b * ldy + j] = sum_k x[b][k] W[j][k].
using RowsFn = void (*)(const uint16_t* w, int64_t in, int64_t j0, int64_t j1, const float* x, int64_t batch,
                        float* y, int64_t ldy);
RowsFn avx512_rows();  // null when not built for it
void plain_rows(const uint16_t* w, int64_t in, int64_t j0, int64_t j1, const float* x, int64_t batch, float* y,
                int64_t ldy);
}  // namespace linear_bf16_detail

}  // namespace omniloc::kernels
