// Parameter, MAC and activation-memory accounting for any backbone, from one shape-only dry run.
//
//   auto net = create_backbone("convnext_large", 9);
//   FlopReport r = analyze_flops(*net, {.height = 128, .width = 512});
//   r.params   // 196,244,169 (exactly torchvision's count: every parameter, no buffers)
//   r.macs     // 44,878,... conv + linear multiply-accumulates
//
// Conventions (say which one you quote):
//   macs                 Conv2d and Linear only: out_elems x Cin/groups x Kh x Kw, no bias (as a
//                        torchvision forward-hook counter computes it). The paper's "FLOPs" column is MACs.
//   flops                2 x macs.
//   fvcore_train_macs    fvcore's FlopCountAnalysis rules on a model left in training mode: macs + 5 per
//                        BatchNorm element + 5 per LayerNorm element + 1 per adaptive-avg-pool input element.
//                        This reproduces the paper's digits for all six backbones (/work/shared/architectures.md).
//   fvcore_eval_macs     the same with BatchNorm at 2 per element (fvcore on an eval-mode model).
//
// How: layers report to layers/layer_trace.h; the dry run runs in training mode (so BatchNorms are not folded
// away and report themselves), under NoGradGuard, with shape_only set so Conv2d and Linear skip their kernels.
// The model's mode and BatchNorm running statistics are restored afterwards.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "engine/tensor.h"
#include "layers/layer_trace.h"
#include "models/backbone.h"

namespace omniloc {

struct FlopOptions {
  int64_t batch = 1;
  int64_t height = 128;
  int64_t width = 512;
};

// One reported layer call, in execution order.
struct LayerRecord {
  std::string name;   // state_dict prefix of the module ("features.5.3.block.3"), "" for the root
  std::string type;   // "Conv2d", "Linear", "BatchNorm2d", "SiLU", ...
  std::string kind;   // Conv2d / Linear only: standard, pointwise, depthwise, grouped, se, linear; else ""
  std::string stage;  // "features.5", "layer3", "classifier", "fc", ...
  Shape output_shape;
  int64_t params = 0;  // parameters of the module itself (for Conv2d / Linear / norms; 0 for the rest)
  int64_t macs = 0;
  int64_t output_bytes = 0;  // float32 bytes of the output at the analysed batch
};

struct FlopReport {
  std::string arch;
  int num_classes = 0;
  Shape input_shape;
  int64_t params = 0;
  int64_t macs = 0;
  int64_t flops = 0;  // 2 x macs
  int64_t fvcore_train_macs = 0;
  int64_t fvcore_eval_macs = 0;
  int64_t batch_norm_elements = 0;
  int64_t layer_norm_elements = 0;
  int64_t avg_pool_input_elements = 0;
  // The kinds in a fixed order: standard, pointwise, depthwise, grouped, se, linear (zeros included).
  std::vector<std::pair<std::string, int64_t>> macs_by_kind;
  std::vector<std::pair<std::string, int64_t>> macs_by_stage;    // in execution order
  std::vector<std::pair<std::string, int64_t>> params_by_stage;  // in state_dict order
  int64_t activation_bytes = 0;       // sum of every reported layer output (float32)
  int64_t peak_storage_bytes = 0;     // engine storage high-water mark during the dry run (see flops.cpp)
  std::vector<LayerRecord> layers;
};

FlopReport analyze_flops(Backbone& net, const FlopOptions& options);

// The state_dict prefix of a module's parent ("layer3.4" for "layer3.4.conv2"; "" at the top).
std::string parent_of(const std::string& name);
// A Conv2d event's kind: "se" inside a SqueezeExcitation (`parent`, may be null), else "pointwise" (1x1,
// groups 1), "standard", "depthwise" (one input channel per group) or "grouped".
std::string conv_kind(const layer_trace::LayerEvent& event, const Module* parent);

// Exactly torchvision's sum(p.numel() for p in model.parameters()).
int64_t count_parameters(Module& net);

// Human-readable summary (the conventions stated first); with `per_layer`, a torchinfo-like table.
std::string format_flop_report(const FlopReport& report, bool per_layer);
// One JSON object: params, macs, flops, fvcore_train_macs, fvcore_eval_macs, by_kind, by_stage,
// activation_bytes, peak_storage_bytes, convention, and (with `per_layer`) layers.
std::string flop_report_json(const FlopReport& report, bool per_layer);

}  // namespace omniloc
