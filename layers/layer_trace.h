// The layer trace: how models/flops.h counts MACs, element-wise work and activation memory without knowing
// any architecture. (Written by "models2"; "models": please call these from Conv2d, Linear, BatchNorm2d,
// the activations and the pools, as the list below says. One thread-local load per layer when no trace runs.)
//
// A layer reports itself once per forward call:
//
//   Tensor Conv2d::forward(const Tensor& x) {
//     if (layer_trace::shape_only()) {                       // the FLOP counter's dry run: no kernel
//       Tensor y = Tensor::zeros(conv_output_shape(...));
//       layer_trace::record_conv(*this, x, y, weight, groups);
//       return y;
//     }
//     Tensor y = ops::conv2d(x, w, b, opts);
//     layer_trace::record_conv(*this, x, y, weight, groups);   // no-op unless a trace is running
//     return y;
//   }
//
// What reports (type strings as torch.nn's class names, so the per-layer table reads like torchinfo's):
//   record_conv    Conv2d            (weight [Cout, Cin/G, Kh, Kw] as registered, not the folded copy)
//   record_linear  Linear            (weight [out, in])
//   record_layer   BatchNorm2d, LayerNorm2d, LayerNorm, ReLU, Hardswish, Hardsigmoid, SiLU, Sigmoid, GELU,
//                  MaxPool2d, AdaptiveAvgPool2d, Dropout, StochasticDepth (the output is what counts)
// A BatchNorm folded into its conv for inference does not run, so it does not report: the FLOP counter runs
// its pass in training mode (batch statistics, no tape) and restores the running statistics afterwards.
//
// shape_only() is true only inside models/flops.h's dry run: Conv2d and Linear (the only expensive layers)
// may then skip their kernel and return zeros of the right shape. Everything else still runs, on zeros.
#pragma once

#include <cstdint>
#include <string>

#include "engine/tensor.h"

namespace omniloc {
class Module;
}

namespace omniloc::layer_trace {

struct LayerEvent {
  const Module* module = nullptr;
  std::string type;          // "Conv2d", "Linear", "BatchNorm2d", ...
  Shape input_shape;
  Shape output_shape;
  // Conv2d and Linear only: weight shape and groups; macs = out_elems x Cin/G x Kh x Kw (no bias).
  Shape weight_shape;
  int64_t groups = 1;
  int64_t macs = 0;
  bool has_bias = false;
};

class Recorder {
 public:
  virtual ~Recorder() = default;
  virtual void on_layer(const LayerEvent& event) = 0;
};

// The recorder of this thread, or nullptr (the usual case).
Recorder* active_recorder();
// True while a shape-only dry run is being traced on this thread.
bool shape_only();

// Installs a recorder for the lifetime of the scope (nesting restores the previous one).
class TraceScope {
 public:
  explicit TraceScope(Recorder& recorder, bool shape_only = false);
  ~TraceScope();
  TraceScope(const TraceScope&) = delete;
  TraceScope& operator=(const TraceScope&) = delete;

 private:
  Recorder* previous_;
  bool previous_shape_only_;
};

void record_conv(const Module& module, const Tensor& input, const Tensor& output, const Tensor& weight,
                 int64_t groups, bool has_bias);
void record_linear(const Module& module, const Tensor& input, const Tensor& output, const Tensor& weight,
                   bool has_bias);
void record_layer(const Module& module, const char* type, const Tensor& input, const Tensor& output);

// Conv2d's output shape for x [N, Cin, H, W] (PyTorch's floor formula); throws std::invalid_argument with the
// shapes when the kernel does not fit. Shared by the dry run and the layers.
Shape conv2d_output_shape(const Shape& input, const Shape& weight, int stride_h, int stride_w, int pad_h,
                          int pad_w, int dilation_h = 1, int dilation_w = 1);

}  // namespace omniloc::layer_trace
