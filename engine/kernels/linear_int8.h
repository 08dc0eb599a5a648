// A linear layer on INT8 weights and INT8 inputs for inference (W8A8): at batch 1 a linear layer is bound by
// reading its weights (AlexNet's three: 218 MB in FP32, 109 MB in BF16, 55 MB here, per query), and the dot
// products must keep up with that read: two cores stream 55 MB from L3 and memory at ~74 GB/s, which FP32 FMAs on
// weights widened from INT8 could not (17 GB/s a core: three instructions per 16 weights), and VPDPBUSD, 64
// byte products an instruction, can. Each weight row is read once per call and used for every image of the batch.
//
// Weights, per output row j, symmetric: scale[j] = max_k |W[j][k]| / 127 and q[j][k] = W[j][k] / scale[j] rounded
// to nearest (ties away from zero), so |W - scale * q| <= scale / 2 = max |W[j]| / 254 for every weight; an
// all-zero row has scale 0 and q 0. Inputs, per image and group of kInputGroup = 64 consecutive inputs, the same
// at each call: t[b][g] = max |x[b][k in g]| / 127, p[b][k] = x[b][k] / t[b][g] rounded to nearest (ties to even),
// in -127..127 (a scale per 64 inputs, not per image, so
// one large input coarsens only its group). y[b][j] = scale[j] sum_g t[b][g] sum_{k in g} q[j][k] p[b][k] +
// bias[j]: each group's sum exact in int32, the sum over groups in FP32.
//
// VPDPBUSD multiplies unsigned by signed bytes: the kernel flips each weight's sign bit (q + 128, in 1..255) and
// starts every 4-product lane from -128 times its 4 inputs' sum, which the driver computes once per call.
//
// Opt in (kernels::set_linear_int8, the CLI's --int8-linear, OMNILOC_LINEAR_INT8=1): a quantised network's
// outputs are near the FP32 ones, not equal to them. The convolutions are not affected.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/kernels/cpu_features.h"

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

// y [batch, out] = the W8A8 product above + bias (bias may be null); threads over the outputs when big enough. A
// non-finite input makes its image's outputs NaN.
void linear_forward_int8(const LinearWeightsInt8& w, const float* x, int64_t batch, const float* bias, float* y);

namespace linear_int8_detail {

constexpr int64_t kInputGroup = 64;

// The inputs of a group of images, quantised: p [images][padded] int8 (zeros past in), t [images][padded / 64]
// scales, and offset [images][padded / 4] = -128 * (the sum of p over each 4 inputs), padded = in rounded up to 64.
struct QuantisedInputs {
  const int8_t* p;
  const float* t;
  const int32_t* offset;
  int64_t padded;
};

// Quantises images [0, batch) of x [batch][in] into the buffers (sized as QuantisedInputs says): the plain loops,
// and the same bits with AVX-512 (a 9216-input image 43 -> ~2 us: the plain division and rounding per input were
// 0.08 ms of AlexNet's query).
void quantise_inputs(const float* x, int64_t batch, int64_t in, int8_t* p, float* t, int32_t* offset);
using QuantiseFn = void (*)(const float* x, int64_t batch, int64_t in, int8_t* p, float* t, int32_t* offset);
QuantiseFn avx512_quantise();
// The quantisation an ISA's kernels use: the AVX-512 one there, the plain loops otherwise.
QuantiseFn quantise_for(Isa isa);

// Raw sums for outputs [j0, j1) of images [0, batch) (batch <= linear_rows_detail::kLinearMaxBatch), before the
// row scale: y[b * ldy + j] = sum_g t[b][g] sum_{k in g} q[j][k] p[b][k].
using RowsFn = void (*)(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const QuantisedInputs& x, int64_t batch,
                        float* y, int64_t ldy);
RowsFn avx512_vnni_rows();  // needs AVX512_VNNI (cpu_features().avx512_vnni)
RowsFn avx2_rows();
// The plain loops (the scalar ISA's rows and the tests' oracle): groups in order, each inner sum in int32.
void plain_rows(const int8_t* q, int64_t in, int64_t j0, int64_t j1, const QuantisedInputs& x, int64_t batch, float* y,
                int64_t ldy);
}  // namespace linear_int8_detail

}  // namespace omniloc::kernels
