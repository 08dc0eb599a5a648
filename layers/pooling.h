// Parameter-free shape layers: nn.MaxPool2d, nn.AdaptiveAvgPool2d, nn.Flatten.
#pragma once

#include "engine/ops.h"
#include "layers/layer.h"

namespace omniloc {

class MaxPool2d : public Layer {
 public:
  // Square kernel; stride defaults to the kernel as in PyTorch.
  MaxPool2d(int kernel, int stride, int padding = 0, bool ceil_mode = false);
  Tensor forward(const Tensor& x) override;
  const ops::MaxPool2dOptions& options() const { return options_; }

 private:
  ops::MaxPool2dOptions options_;
};

class AdaptiveAvgPool2d : public Layer {
 public:
  AdaptiveAvgPool2d(int64_t out_h, int64_t out_w) : out_h_(out_h), out_w_(out_w) {}
  Tensor forward(const Tensor& x) override;
  int64_t out_h() const { return out_h_; }
  int64_t out_w() const { return out_w_; }

 private:
  int64_t out_h_, out_w_;
};

class Flatten : public Layer {
 public:
  explicit Flatten(int64_t start_dim = 1) : start_dim_(start_dim) {}
  Tensor forward(const Tensor& x) override { return ops::flatten(x, start_dim_); }

 private:
  int64_t start_dim_;
};

}  // namespace omniloc
