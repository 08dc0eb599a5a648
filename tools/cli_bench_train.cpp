// `omniloc bench train --arch A ...`: times whole training steps on random weights, random inputs and random
// labels, the step localization/trainer.cpp runs for every batch: zero_grad, a train-mode forward (BatchNorm
// with batch statistics, dropout on), cross-entropy, backward through the tape, an SGD step (momentum 0.9,
// lr 1e-3, as the paper's fine-tuning). Wall and process CPU seconds per step, images/s, peak memory; with
// --profile the step split into forward / backward / optimizer and the backward pass per tape op.
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "engine/autograd.h"
#include "engine/kernels/cpu_features.h"
#include "engine/ops.h"
#include "engine/optim.h"
#include "engine/random.h"
#include "engine/threading.h"
#include "models/backbone.h"
#include "tools/bench_modes.h"
#include "tools/cli.h"
#include "tools/cli_bench_measure.h"

namespace omniloc::cli {

const char* const kBenchTrainUsage =
    "usage: omniloc bench train --arch A [--batch 16 --height 128 --width 512 --threads T --classes 9]\n"
    "                           [--warmup 3 --runs 3 --seed 1] [--json] [--profile [--top 15]]\n"
    "  Times full training steps of backbone A with random weights, inputs and labels, as `omniloc train` runs\n"
    "  them: zero_grad, train-mode forward (batch statistics), cross-entropy, backward, SGD step (momentum 0.9,\n"
    "  lr 1e-3). Prints min / median / max seconds per step (wall) and the median process CPU seconds,\n"
    "  images/s at the median, peak RSS (VmHWM) and the engine's storage peak over the timed steps (live plus\n"
    "  what the allocator keeps free, and live alone).\n"
    "  --profile: the median step split into forward / backward / optimizer, and the backward pass per tape\n"
    "  op: summed by op name, then the --top slowest ops (name and output shape; 0: all).\n"
    "  Three warm-up steps by default: the storage arena still grows in the second and third steps.";

namespace {

// One step's times, in seconds (wall), by phase.
struct StepTimes {
  double wall = 0, cpu = 0;
  double forward = 0, backward = 0, optimizer = 0;
  double storage_after_forward_mib = 0;  // live + cached storages when backward starts: what the tape holds
  double cached_after_forward_mib = 0;   // of which freed buffers the storage cache keeps
  float loss = 0;
};

// The trainer's step (localization/trainer.cpp train_classifier), with clocks between the phases.
StepTimes training_step(Backbone& net, Sgd& sgd, const Tensor& images, const std::vector<int64_t>& labels) {
  StepTimes t;
  const double w0 = wall_seconds(), c0 = cpu_seconds();
  sgd.zero_grad();
  const BackboneOutput out = net.forward(images);
  Tensor loss = ops::cross_entropy(out.logits, labels);
  t.loss = loss.item();
  t.storage_after_forward_mib = static_cast<double>(storage_bytes_in_use()) / (1024.0 * 1024.0);
  t.cached_after_forward_mib = static_cast<double>(storage_bytes_cached()) / (1024.0 * 1024.0);
  const double w1 = wall_seconds();
  loss.backward();
  const double w2 = wall_seconds();
  sgd.step();
  const double w3 = wall_seconds();
  t.wall = w3 - w0;
  t.cpu = cpu_seconds() - c0;
  t.forward = w1 - w0;
  t.backward = w2 - w1;
  t.optimizer = w3 - w2;
  return t;
}

std::string op_label(const BackwardOpRecord& r) { return std::string(r.name) + " " + shape_to_string(r.output_shape); }

struct OpSum {
  std::string name;
  double seconds = 0;
  int64_t count = 0;
};

// Sums records (over all profiled steps) by `key`, slowest first; seconds are per step.
std::vector<OpSum> sum_by(const std::vector<BackwardOpRecord>& records, int steps,
                          std::string (*key)(const BackwardOpRecord&)) {
  std::map<std::string, OpSum> acc;
  for (const auto& r : records) {
    OpSum& s = acc[key(r)];
    s.name = key(r);
    s.seconds += r.seconds / steps;
    s.count += 1;
  }
  std::vector<OpSum> out;
  for (auto& [k, v] : acc) {
    v.count /= steps;
    out.push_back(v);
  }
  std::sort(out.begin(), out.end(), [](const OpSum& a, const OpSum& b) { return a.seconds > b.seconds; });
  return out;
}

std::string op_kind(const BackwardOpRecord& r) { return r.name; }

nlohmann::ordered_json sums_json(const std::vector<OpSum>& sums, size_t limit) {
  nlohmann::ordered_json a = nlohmann::ordered_json::array();
  for (size_t i = 0; i < sums.size() && i < limit; ++i)
    a.push_back({{"op", sums[i].name}, {"count", sums[i].count}, {"seconds", sums[i].seconds}});
  return a;
}

}  // namespace

int run_bench_train(const std::vector<std::string>& args) {
  ArgParser p(args, {"arch", "height", "width", "batch", "threads", "classes", "warmup", "runs", "seed", "top"},
              {"json", "profile"});
  if (!p.positionals().empty()) throw UsageError("unexpected argument '" + p.positionals()[0] + "'");
  const std::string arch = p.required("arch");
  const int64_t height = p.get_int64("height", 128), width = p.get_int64("width", 512);
  const int64_t batch = p.get_int64("batch", 16);
  const int classes = p.get_int("classes", 9);
  const int warmup = p.get_int("warmup", 3), runs = p.get_int("runs", 3), top = p.get_int("top", 15);
  const uint64_t seed = static_cast<uint64_t>(p.get_int64("seed", 1));
  if (height <= 0 || width <= 0 || batch <= 0 || classes <= 0 || warmup < 0 || runs <= 0 || top < 0)
    throw UsageError("--height, --width, --batch, --classes and --runs must be positive, --warmup and --top >= 0");
  if (batch < 2) throw UsageError("--batch must be at least 2: BatchNorm's batch statistics need two values");
  apply_threads(p);

  auto net = create_backbone(arch, classes);
  net->reset_parameters(seed);
  net->train(true);
  net->set_random_seed(seed + 2);
  const std::vector<Tensor> params = net->parameters();
  int64_t n_params = 0;
  for (const Tensor& t : params) n_params += t.numel();
  const double weights_mib = static_cast<double>(n_params) * sizeof(float) / (1024.0 * 1024.0);
  Sgd sgd(params, {.lr = 1e-3f, .momentum = 0.9f});

  Rng rng(seed + 1);
  const Tensor images = Tensor::uniform({batch, 3, height, width}, rng, 0.0f, 1.0f);
  std::vector<int64_t> labels(static_cast<size_t>(batch));
  for (auto& l : labels) l = rng.uniform_int(classes);

  for (int i = 0; i < warmup; ++i) training_step(*net, sgd, images, labels);
  reset_storage_peak();
  std::vector<BackwardOpRecord> records;
  if (p.flag("profile")) set_backward_profile(&records);
  std::vector<StepTimes> steps;
  for (int i = 0; i < runs; ++i) {
    steps.push_back(training_step(*net, sgd, images, labels));
    if (!std::isfinite(steps.back().loss)) {
      set_backward_profile(nullptr);
      throw std::runtime_error("bench train: " + arch + " step " + std::to_string(i + 1) + " gave a non-finite loss");
    }
  }
  set_backward_profile(nullptr);

  auto column = [&](double StepTimes::*field) {
    std::vector<double> v;
    for (const auto& s : steps) v.push_back(s.*field);
    return v;
  };
  const std::vector<double> wall = column(&StepTimes::wall), cpu = column(&StepTimes::cpu);
  const double median = median_of(wall), cpu_median = median_of(cpu);
  const double lo = *std::min_element(wall.begin(), wall.end()), hi = *std::max_element(wall.begin(), wall.end());
  const double images_per_s = static_cast<double>(batch) / median;
  const double rss = peak_rss_mib();
  const double storage_peak = static_cast<double>(storage_bytes_peak()) / (1024.0 * 1024.0);
  const double live_peak = static_cast<double>(storage_bytes_live_peak()) / (1024.0 * 1024.0);
  const double fwd = median_of(column(&StepTimes::forward)), bwd = median_of(column(&StepTimes::backward));
  const double opt = median_of(column(&StepTimes::optimizer));
  const double after_forward = median_of(column(&StepTimes::storage_after_forward_mib));
  const double cached_after_forward = median_of(column(&StepTimes::cached_after_forward_mib));
  const auto by_kind = sum_by(records, runs, op_kind), by_op = sum_by(records, runs, op_label);
  const size_t limit = top == 0 ? by_op.size() : static_cast<size_t>(top);

  if (p.flag("json")) {
    nlohmann::ordered_json j;
    j["arch"] = arch;
    j["batch"] = batch;
    j["height"] = height;
    j["width"] = width;
    j["threads"] = num_threads();
    j["classes"] = classes;
    j["isa"] = kernels::isa_name(kernels::active_isa());
    j["warmup"] = warmup;
    j["runs"] = runs;
    j["min_s"] = lo;
    j["median_s"] = median;
    j["max_s"] = hi;
    j["times_s"] = wall;
    j["cpu_median_s"] = cpu_median;
    j["cpu_times_s"] = cpu;
    j["images_per_s"] = images_per_s;
    j["loss_first"] = steps.front().loss;
    j["loss_last"] = steps.back().loss;
    j["params"] = n_params;
    j["weights_mb"] = weights_mib;
    j["peak_rss_mb"] = rss;
    j["storage_peak_mb"] = storage_peak;
    j["storage_live_peak_mb"] = live_peak;
    if (p.flag("profile")) {
      j["forward_s"] = fwd;
      j["backward_s"] = bwd;
      j["optimizer_s"] = opt;
      j["storage_after_forward_mb"] = after_forward;
      j["cached_after_forward_mb"] = cached_after_forward;
      j["backward_by_op"] = sums_json(by_kind, by_kind.size());
      j["backward_top"] = sums_json(by_op, limit);
    }
    std::printf("%s\n", j.dump().c_str());
    return 0;
  }
  std::printf("%s  training step  batch %lld  input 3x%lldx%lld  threads %d  kernels %s\n", arch.c_str(),
              static_cast<long long>(batch), static_cast<long long>(height), static_cast<long long>(width),
              num_threads(), kernels::isa_name(kernels::active_isa()));
  std::printf("  %d warm-up, %d timed steps: min %.3f s  median %.3f s  max %.3f s  (process CPU %.3f s)\n", warmup,
              runs, lo, median, hi, cpu_median);
  std::printf("  %.1f images/s at the median; loss %.4f -> %.4f\n", images_per_s, steps.front().loss,
              steps.back().loss);
  std::printf("  peak RSS %.1f MiB, engine storage peak %.1f MiB (live + cached buffers; live alone %.1f MiB),\n"
              "  weights %.1f MiB\n",
              rss, storage_peak, live_peak, weights_mib);
  if (!p.flag("profile")) return 0;
  const double total = fwd + bwd + opt;
  std::printf("\n  median phases: forward %.3f s (%.0f%%)  backward %.3f s (%.0f%%)  optimizer %.3f s (%.0f%%)\n", fwd,
              100 * fwd / total, bwd, 100 * bwd / total, opt, 100 * opt / total);
  std::printf("  engine storage when backward starts: %.1f MiB: %.1f live (the tape's saved tensors, weights, grads,\n"
              "    momentum), %.1f freed buffers the storage cache keeps for reuse\n",
              after_forward, after_forward - cached_after_forward, cached_after_forward);
  double profiled = 0;
  for (const auto& s : by_kind) profiled += s.seconds;
  std::printf("\n  backward by op (per step, %.3f s in op closures):\n", profiled);
  for (const auto& s : by_kind)
    std::printf("    %-22s %6lld x  %8.3f s  %5.1f%%\n", s.name.c_str(), static_cast<long long>(s.count), s.seconds,
                100 * s.seconds / std::max(profiled, 1e-12));
  std::printf("\n  slowest backward ops (per step):\n");
  for (size_t i = 0; i < by_op.size() && i < limit; ++i)
    std::printf("    %-40s %4lld x  %8.4f s  %5.1f%%\n", by_op[i].name.c_str(), static_cast<long long>(by_op[i].count),
                by_op[i].seconds, 100 * by_op[i].seconds / std::max(profiled, 1e-12));
  return 0;
}

}  // namespace omniloc::cli
