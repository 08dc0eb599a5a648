// Per-layer inference timing: where a backbone's forward pass spends its time (`omniloc bench --profile`).
//
//   ProfileReport p = profile_forward(*net, x, {.runs = 5});
//   p.layers       // every reported layer in execution order, with its median time over the runs
//   p.by_kind      // conv kinds (standard, pointwise, depthwise, grouped, se), linear, and the other layer types
//
// How: the layers report to layers/layer_trace.h at the end of their forward; the time since the previous
// report is charged to the reporting layer. So a layer's time also holds the unreported work just before it
// (residual adds, reshapes and permutes, a folded BatchNorm's nothing): in ResNet the add before a block's last
// ReLU is charged to that ReLU. The first layer's time starts at the forward call.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "engine/tensor.h"
#include "models/backbone.h"

namespace omniloc {

struct ProfileOptions {
  int warmup = 1;
  int runs = 5;
  // Process CPU time instead of wall time: on a loaded machine a one-thread run's CPU time excludes the
  // time the OS gave to other processes (sums over threads, so not for multi-thread runs).
  bool cpu_time = false;
};

struct ProfiledLayer {
  std::string name;   // state_dict prefix ("layer3.4.conv2")
  std::string type;   // "Conv2d", "ReLU", ...
  std::string kind;   // Conv2d / Linear: standard, pointwise, depthwise, grouped, se, linear; else ""
  Shape input_shape, output_shape, weight_shape;
  int64_t groups = 1;
  int64_t macs = 0;
  double median_ms = 0;  // over the runs
};

struct ProfileGroup {
  std::string key;  // a conv kind, "linear", or a layer type
  int64_t calls = 0;
  int64_t macs = 0;
  double ms = 0;    // sum of the layers' medians
};

struct ProfileReport {
  std::string arch;
  Shape input_shape;
  int threads = 1;
  int runs = 0;
  bool cpu_time = false;
  double total_ms = 0;           // sum of the layers' medians
  double forward_median_ms = 0;  // median of the whole forward calls (the two differ by the tail after the
                                 // last report and by the medians not adding up exactly)
  int64_t macs = 0;
  std::vector<ProfiledLayer> layers;
  std::vector<ProfileGroup> by_kind;  // sorted by time, largest first
};

ProfileReport profile_forward(Backbone& net, const Tensor& x, const ProfileOptions& options);

// Table: the summary by kind, then the `top` slowest layers (all when top <= 0). GFLOP/s and % of the FP32
// peak (`peak_gflops`, the machine's: per core x threads) are printed where a layer has MACs.
std::string format_profile(const ProfileReport& report, int top, double peak_gflops);
std::string profile_json(const ProfileReport& report, double peak_gflops);

}  // namespace omniloc
