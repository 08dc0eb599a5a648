// `omniloc bench --arch A ...`: whole-backbone inference timing with random weights (reset_parameters, no
// file), in the spirit of ncnn's benchncnn: eval mode, no tape, warm-up runs, then timed runs; min / median /
// max milliseconds, GFLOP/s = 2 x MACs / median, peak RSS (VmHWM) and the engine's storage high-water mark.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "engine/autograd.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/linear_int8.h"
#include "engine/random.h"
#include "engine/threading.h"
#include "models/backbone.h"
#include "models/flops.h"
#include "models/profile.h"
#include "engine/kernels/conv2d.h"
#include "tools/bench_modes.h"
#include "tools/cli.h"
#include "tools/cli_bench_measure.h"

namespace omniloc::cli {

const char* const kBenchModelUsage =
    "usage: omniloc bench --arch A [--height 128 --width 512 --batch 1 --threads T --classes 9]\n"
    "                     [--warmup 2 --runs 5 --seed 1] [--precision fp32|bf16] [--winograd on|lean|off]\n"
    "                     [--int8-linear]\n"
    "                     [--json] [--keep-weights] [--cpu-time]\n"
    "                     [--profile [--top 25] [--peak-gflops G]]\n"
    "  Times eval-mode forward passes of backbone A with random weights (no model file). Prints min / median /\n"
    "  max ms, GFLOP/s (2 x conv+linear MACs / median) and peak memory (VmHWM and engine storage peak).\n"
    "  The network runs as omniloc infer runs it: prepared for inference only (weights packed once, the plain\n"
    "  copies they replace released); --keep-weights keeps both copies, as a trainable model holds them.\n"
    "  --precision bf16: GEMM convolutions and linear layers in bfloat16 with FP32 sums (AVX512_BF16).\n"
    "  --winograd off: 3x3 and 5x5 stride-1 convolutions by im2col GEMM instead of Winograd (FP32). lean:\n"
    "  Winograd with its transformed weights made at each forward from the plain ones (FP32; less memory).\n"
    "  --profile: per-layer median times instead, summed by kind (pointwise, depthwise, ... conv, linear, the\n"
    "  other layer types) with GFLOP/s and % of the FP32 peak (--peak-gflops, default 232 per core x threads),\n"
    "  then the --top slowest layers (0: all); with --json, every layer as JSON. --cpu-time: process CPU time\n"
    "  instead of wall time, for the passes and for --profile's layers (robust to other load for one-thread\n"
    "  runs; with two threads it also counts the OpenMP workers' waiting).";

int run_bench_model(const std::vector<std::string>& args) {
  ArgParser p(args, {"arch", "height", "width", "batch", "threads", "classes", "warmup", "runs", "seed", "top", "peak-gflops",
                     "precision", "winograd"},
              {"json", "profile", "cpu-time", "keep-weights", "int8-linear"});
  if (!p.positionals().empty()) throw UsageError("unexpected argument '" + p.positionals()[0] + "'");
  const std::string arch = p.required("arch");
  const int64_t height = p.get_int64("height", 128), width = p.get_int64("width", 512);
  const int64_t batch = p.get_int64("batch", 1);
  const int classes = p.get_int("classes", 9);
  const int warmup = p.get_int("warmup", 2), runs = p.get_int("runs", 5);
  const uint64_t seed = static_cast<uint64_t>(p.get_int64("seed", 1));
  if (height <= 0 || width <= 0 || batch <= 0 || classes <= 0 || warmup < 0 || runs <= 0)
    throw UsageError("--height, --width, --batch, --classes and --runs must be positive, --warmup >= 0");
  apply_threads(p);
  apply_precision(p);
  apply_winograd(p);
  apply_int8_linear(p);

  auto net = create_backbone(arch, classes);
  net->reset_parameters(seed);
  net->eval();
  const FlopReport flops = analyze_flops(*net, {.batch = batch, .height = height, .width = width});
  const double weights_mib = static_cast<double>(flops.params) * sizeof(float) / (1024.0 * 1024.0);
  // As omniloc infer and the Localizer run: weights packed once, the plain copies they replace released
  // (--keep-weights: both kept, packed lazily, as before), for --profile too: it times what the bench times
  // (the SE blocks' 1x1 convs ran 2-4x slower on the released weights' panels before they kept their plain
  // weights, unseen by a profile of the kept ones).
  if (!p.flag("keep-weights")) {
    net->prepare_inference();
    release_cached_storage();  // the construction's temporaries
  }

  Rng rng(seed + 1);
  const Tensor x = Tensor::uniform({batch, 3, height, width}, rng, 0.0f, 1.0f);
  if (p.flag("profile")) {
    // 232 GFLOP/s per core: 2 FMA pipes x 16 floats x 2 FLOPs x 3.6 GHz on this machine (issue 7).
    const double peak = p.get_double("peak-gflops", 232.0 * num_threads());
    const ProfileReport prof = profile_forward(*net, x, {.warmup = warmup, .runs = runs, .cpu_time = p.flag("cpu-time")});
    if (p.flag("json"))
      std::printf("%s\n", profile_json(prof, peak).c_str());
    else
      std::printf("%s", format_profile(prof, p.get_int("top", 25), peak).c_str());
    return 0;
  }
  NoGradGuard no_grad;
  for (int i = 0; i < warmup; ++i) net->forward(x);
  reset_storage_peak();
  // --cpu-time: the process's CPU time (all threads) per pass instead of wall time: the A/B figure for one
  // thread on a loaded machine (with two it also counts the OpenMP workers' spinning).
  const bool cpu_time = p.flag("cpu-time");
  const auto now = [cpu_time] { return cpu_time ? cpu_seconds() : wall_seconds(); };
  std::vector<double> ms;
  for (int i = 0; i < runs; ++i) {
    const double t0 = now();
    BackboneOutput out = net->forward(x);
    ms.push_back((now() - t0) * 1e3);
    if (!out.logits.defined()) throw std::runtime_error("bench: " + arch + " returned no logits");
  }
  const double median = median_of(ms);
  const auto [fastest, slowest] = std::minmax_element(ms.begin(), ms.end());
  double mean = 0;
  for (double v : ms) mean += v / static_cast<double>(ms.size());
  const double gflops = 2.0 * static_cast<double>(flops.macs) / (median * 1e-3) / 1e9;
  const double rss = peak_rss_mib();
  const double storage_peak = static_cast<double>(storage_bytes_peak()) / (1024.0 * 1024.0);

  if (p.flag("json")) {
    nlohmann::ordered_json j;
    j["arch"] = arch;
    j["batch"] = batch;
    j["height"] = height;
    j["width"] = width;
    j["threads"] = num_threads();
    j["isa"] = kernels::isa_name(kernels::active_isa());
    j["precision"] = kernels::precision_name(kernels::packing_precision());
    j["winograd"] = !kernels::conv_winograd_enabled() ? "off" : kernels::conv_winograd_lean() ? "lean" : "on";
    j["int8_linear"] = kernels::linear_int8_enabled();
    j["warmup"] = warmup;
    j["runs"] = runs;
    j["clock"] = cpu_time ? "process_cpu" : "wall";
    j["min_ms"] = *fastest;
    j["median_ms"] = median;
    j["mean_ms"] = mean;
    j["max_ms"] = *slowest;
    j["times_ms"] = ms;
    j["macs"] = flops.macs;
    j["gflops"] = gflops;
    j["peak_rss_mb"] = rss;
    j["storage_peak_mb"] = storage_peak;
    j["weights_mb"] = weights_mib;
    j["inference_only"] = net->inference_only();
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("%s  batch %lld  input 3x%lldx%lld  threads %d  kernels %s %s%s\n", arch.c_str(),
                static_cast<long long>(batch), static_cast<long long>(height), static_cast<long long>(width),
                num_threads(), kernels::isa_name(kernels::active_isa()),
                kernels::precision_name(kernels::packing_precision()),
                !kernels::conv_winograd_enabled() ? " (winograd off)"
                : kernels::conv_winograd_lean()   ? " (winograd lean)"
                                                  : "");
    std::printf("  %d warm-up, %d timed runs%s: min %.2f ms  median %.2f ms  max %.2f ms  (mean %.2f)\n", warmup,
                runs, cpu_time ? " (process CPU time)" : "", *fastest, median, *slowest, mean);
    std::printf("  %.2f GFLOP/s  (FLOPs = 2 x %.3f G conv+linear MACs, at the median)\n", gflops,
                static_cast<double>(flops.macs) / 1e9);
    std::printf("  peak RSS %.1f MiB (%.2fx the weights), engine storage peak %.1f MiB (live + cached buffers), weights "
                "%.1f MiB%s\n",
                rss, weights_mib > 0 ? rss / weights_mib : 0.0, storage_peak, weights_mib,
                net->inference_only() ? "" : " (plain copies kept)");
  }
  return 0;
}

}  // namespace omniloc::cli
