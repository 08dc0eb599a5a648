// Shape ops: reshape, flatten and permute, each with backward.
//   reshape / flatten  y shares x's storage (a contiguous view, as PyTorch's view); gx = gy viewed as x's shape
//   permute            y[j...] = x[dims applied], copied to a contiguous tensor; gx = gy permuted by dims^-1
#include <numeric>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/autograd.h"
#include "engine/ops.h"

namespace omniloc::ops {

namespace {

Shape resolve_shape(const Shape& x_shape, const Shape& requested) {
  const int64_t n = shape_numel(x_shape);
  Shape out = requested;
  int64_t known = 1, infer_at = -1;
  for (size_t i = 0; i < out.size(); ++i) {
    if (out[i] == -1) {
      if (infer_at >= 0)
        throw std::invalid_argument("reshape: more than one -1 in " + shape_to_string(requested));
      infer_at = static_cast<int64_t>(i);
    } else if (out[i] < 0) {
      throw std::invalid_argument("reshape: negative dimension in " + shape_to_string(requested));
    } else {
      known *= out[i];
    }
  }
  if (infer_at >= 0) {
    if (known == 0 || n % known != 0)
      throw std::invalid_argument("reshape: cannot infer -1 in " + shape_to_string(requested) + " for " +
                                  shape_to_string(x_shape));
    out[static_cast<size_t>(infer_at)] = n / known;
  }
  if (shape_numel(out) != n)
    throw std::invalid_argument("reshape: cannot reshape " + shape_to_string(x_shape) + " (" + std::to_string(n) +
                                " elements) to " + shape_to_string(requested));
  return out;
}

Tensor view_with_grad(const char* name, const Tensor& x_in, const Shape& shape) {
  const Tensor x = x_in.contiguous();
  // A fresh handle over the same storage; the tape links it to x.
  Tensor y = x.view(shape);
  if (any_requires_grad({&x})) {
    record_op(name, y, [tx = GradTarget(x)](const Tensor& g) { accumulate_grad(tx, g.contiguous().view(tx.shape())); });
  }
  return y;
}

// out[j] = in[sum_k idx_k * in_stride[dims[k]]]: walks the output in order with an odometer.
void permute_copy(const float* in, const Shape& in_shape, const std::vector<int64_t>& dims, float* out) {
  const Shape in_strides = contiguous_strides(in_shape);
  const size_t rank = dims.size();
  Shape out_shape(rank), src_stride(rank);
  for (size_t k = 0; k < rank; ++k) {
    out_shape[k] = in_shape[static_cast<size_t>(dims[k])];
    src_stride[k] = in_strides[static_cast<size_t>(dims[k])];
  }
  const int64_t n = shape_numel(out_shape);
  if (n == 0) return;
  if (rank == 0) {
    out[0] = in[0];
    return;
  }
  // The innermost output dimension is a strided gather; the odometer handles the rest.
  const int64_t inner = out_shape[rank - 1], inner_stride = src_stride[rank - 1];
  std::vector<int64_t> idx(rank, 0);
  int64_t src = 0;
  for (int64_t j = 0; j < n; j += inner) {
    for (int64_t i = 0; i < inner; ++i) out[j + i] = in[src + i * inner_stride];
    for (size_t d = rank - 1; d-- > 0;) {
      if (++idx[d] < out_shape[d]) {
        src += src_stride[d];
        break;
      }
      src -= src_stride[d] * (out_shape[d] - 1);
      idx[d] = 0;
    }
  }
}

}  // namespace

Tensor reshape(const Tensor& x, const Shape& shape) { return view_with_grad("reshape", x, resolve_shape(x.shape(), shape)); }

Tensor flatten(const Tensor& x, int64_t start_dim) {
  const int64_t rank = x.dim();
  if (rank == 0) return view_with_grad("flatten", x, {1});
  const int64_t s = start_dim < 0 ? start_dim + rank : start_dim;
  if (s < 0 || s >= rank)
    throw std::invalid_argument("flatten: start_dim " + std::to_string(start_dim) + " out of range for " +
                                shape_to_string(x.shape()));
  Shape out(x.shape().begin(), x.shape().begin() + s);
  int64_t rest = 1;
  for (int64_t d = s; d < rank; ++d) rest *= x.size(d);
  out.push_back(rest);
  return view_with_grad("flatten", x, out);
}

Tensor permute(const Tensor& x_in, const std::vector<int64_t>& dims_in) {
  const int64_t rank = x_in.dim();
  if (static_cast<int64_t>(dims_in.size()) != rank)
    throw std::invalid_argument("permute: " + std::to_string(dims_in.size()) + " dims for input " +
                                shape_to_string(x_in.shape()));
  std::vector<int64_t> dims(dims_in);
  std::vector<bool> seen(static_cast<size_t>(rank), false);
  for (auto& d : dims) {
    if (d < 0) d += rank;
    if (d < 0 || d >= rank || seen[static_cast<size_t>(d)])
      throw std::invalid_argument("permute: dims are not a permutation of 0.." + std::to_string(rank - 1) +
                                  " for input " + shape_to_string(x_in.shape()));
    seen[static_cast<size_t>(d)] = true;
  }
  const Tensor x = x_in.contiguous();
  Shape out_shape(static_cast<size_t>(rank));
  for (int64_t k = 0; k < rank; ++k) out_shape[k] = x.size(dims[k]);
  Tensor y = Tensor::empty(out_shape);
  permute_copy(x.data(), x.shape(), dims, y.data());
  if (any_requires_grad({&x})) {
    std::vector<int64_t> inverse(static_cast<size_t>(rank));
    for (int64_t k = 0; k < rank; ++k) inverse[static_cast<size_t>(dims[k])] = k;
    record_op("permute", y, [tx = GradTarget(x), inverse](const Tensor& g) {
      const Tensor gy = g.contiguous();
      Tensor gx = Tensor::empty(tx.shape());
      permute_copy(gy.data(), gy.shape(), inverse, gx.data());
      accumulate_grad_owned(tx, std::move(gx));
    });
  }
  return y;
}

}  // namespace omniloc::ops
