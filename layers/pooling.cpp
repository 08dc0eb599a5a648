#include "layers/pooling.h"

#include <stdexcept>
#include <string>

#include "layers/layer_trace.h"

namespace omniloc {

MaxPool2d::MaxPool2d(int kernel, int stride, int padding, bool ceil_mode) {
  if (kernel <= 0 || stride <= 0 || padding < 0 || 2 * padding > kernel)
    throw std::invalid_argument("MaxPool2d: bad kernel " + std::to_string(kernel) + " stride " +
                                std::to_string(stride) + " padding " + std::to_string(padding));
  options_ = ops::MaxPool2dOptions{.kernel_h = kernel, .kernel_w = kernel, .stride_h = stride, .stride_w = stride,
                                   .pad_h = padding, .pad_w = padding, .ceil_mode = ceil_mode};
}

Tensor MaxPool2d::forward(const Tensor& x) {
  Tensor y = ops::max_pool2d(x, options_);
  layer_trace::record_layer(*this, "MaxPool2d", x, y);
  return y;
}

Tensor AdaptiveAvgPool2d::forward(const Tensor& x) {
  Tensor y = ops::adaptive_avg_pool2d(x, out_h_, out_w_);
  layer_trace::record_layer(*this, "AdaptiveAvgPool2d", x, y);
  return y;
}

}  // namespace omniloc
