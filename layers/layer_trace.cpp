#include "layers/layer_trace.h"

#include <stdexcept>

namespace omniloc::layer_trace {

namespace {
thread_local Recorder* t_recorder = nullptr;
thread_local bool t_shape_only = false;
}  // namespace

Recorder* active_recorder() { return t_recorder; }
bool shape_only() { return t_recorder != nullptr && t_shape_only; }

TraceScope::TraceScope(Recorder& recorder, bool shape_only_run)
    : previous_(t_recorder), previous_shape_only_(t_shape_only) {
  t_recorder = &recorder;
  t_shape_only = shape_only_run;
}

TraceScope::~TraceScope() {
  t_recorder = previous_;
  t_shape_only = previous_shape_only_;
}

void record_conv(const Module& module, const Tensor& input, const Tensor& output, const Tensor& weight,
                 int64_t groups, bool has_bias) {
  Recorder* r = t_recorder;
  if (r == nullptr) return;
  LayerEvent e;
  e.module = &module;
  e.type = "Conv2d";
  e.input_shape = input.shape();
  e.output_shape = output.shape();
  e.weight_shape = weight.shape();
  e.groups = groups;
  e.has_bias = has_bias;
  // out_elems x (Cin / G) x Kh x Kw: weight [Cout, Cin/G, Kh, Kw] holds the last three factors.
  e.macs = output.numel() * (weight.numel() / weight.size(0));
  r->on_layer(e);
}

void record_linear(const Module& module, const Tensor& input, const Tensor& output, const Tensor& weight,
                   bool has_bias) {
  Recorder* r = t_recorder;
  if (r == nullptr) return;
  LayerEvent e;
  e.module = &module;
  e.type = "Linear";
  e.input_shape = input.shape();
  e.output_shape = output.shape();
  e.weight_shape = weight.shape();
  e.has_bias = has_bias;
  e.macs = output.numel() * weight.size(1);  // every output element is a dot product over `in`
  r->on_layer(e);
}

void record_layer(const Module& module, const char* type, const Tensor& input, const Tensor& output) {
  Recorder* r = t_recorder;
  if (r == nullptr) return;
  LayerEvent e;
  e.module = &module;
  e.type = type;
  e.input_shape = input.shape();
  e.output_shape = output.shape();
  r->on_layer(e);
}

Shape conv2d_output_shape(const Shape& input, const Shape& weight, int stride_h, int stride_w, int pad_h,
                          int pad_w, int dilation_h, int dilation_w) {
  if (input.size() != 4 || weight.size() != 4)
    throw std::invalid_argument("conv2d: expected input [N, C, H, W] and weight [Cout, Cin/G, Kh, Kw], got " +
                                shape_to_string(input) + " and " + shape_to_string(weight));
  const int64_t eff_h = int64_t(dilation_h) * (weight[2] - 1) + 1;
  const int64_t eff_w = int64_t(dilation_w) * (weight[3] - 1) + 1;
  const int64_t span_h = input[2] + 2 * int64_t(pad_h) - eff_h;
  const int64_t span_w = input[3] + 2 * int64_t(pad_w) - eff_w;
  if (span_h < 0 || span_w < 0 || stride_h <= 0 || stride_w <= 0)
    throw std::invalid_argument("conv2d: kernel " + shape_to_string(weight) + " does not fit input " +
                                shape_to_string(input) + " with padding " + std::to_string(pad_h) + "x" +
                                std::to_string(pad_w));
  return {input[0], weight[0], span_h / stride_h + 1, span_w / stride_w + 1};
}

}  // namespace omniloc::layer_trace
