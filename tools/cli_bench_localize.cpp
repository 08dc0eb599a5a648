// `omniloc bench localize --arch A ...`: the hierarchical localization of one query, timed as the paper's
// timing table does (network forward + nearest-neighbour search in the predicted room, batch 1), for a backbone
// with random weights and a map of random descriptors (no files needed). Only the timing means something
// here: with random weights the room and position are arbitrary.
#include <algorithm>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/random.h"
#include "engine/threading.h"
#include "localization/localizer.h"
#include "tools/bench_modes.h"
#include "tools/cli.h"
#include "tools/cli_bench_measure.h"

namespace omniloc::cli {

const char* const kBenchLocalizeUsage =
    "usage: omniloc bench localize --arch A [--map-size 1000 --rooms 9 --height 128 --width 512 --threads T]\n"
    "                              [--warmup 2 --runs 10 --seed 1] [--precision fp32|bf16] [--winograd on|lean|off]\n"
    "                              [--int8-linear]\n"
    "                              [--json]\n"
    "  Times Localizer::localize_tensor (network + search among the predicted room's map images, batch 1) with\n"
    "  random weights and a map of --map-size random descriptors spread evenly over --rooms rooms. Prints the\n"
    "  median network, search and total milliseconds per query.";

int run_bench_localize(const std::vector<std::string>& args) {
  ArgParser p(args, {"arch", "map-size", "rooms", "height", "width", "threads", "warmup", "runs", "seed", "precision", "winograd"}, {"json", "int8-linear"});
  if (!p.positionals().empty()) throw UsageError("unexpected argument '" + p.positionals()[0] + "'");
  const std::string arch = p.required("arch");
  const int64_t map_size = p.get_int64("map-size", 1000);
  const int rooms = p.get_int("rooms", 9);
  const int height = p.get_int("height", 128), width = p.get_int("width", 512);
  const int warmup = p.get_int("warmup", 2), runs = p.get_int("runs", 10);
  const uint64_t seed = static_cast<uint64_t>(p.get_int64("seed", 1));
  if (map_size <= 0 || rooms <= 0 || height <= 0 || width <= 0 || warmup < 0 || runs <= 0)
    throw UsageError("--map-size, --rooms, --height, --width and --runs must be positive, --warmup >= 0");
  apply_threads(p);
  apply_precision(p);
  apply_winograd(p);
  apply_int8_linear(p);

  LoadedModel model;
  model.net = create_backbone(arch, rooms);
  model.net->reset_parameters(seed);
  model.net->eval();
  model.meta.arch = arch;
  model.meta.num_classes = rooms;
  for (int r = 0; r < rooms; ++r) model.meta.class_names.push_back("room" + std::to_string(r));
  model.meta.input_height = height;
  model.meta.input_width = width;

  const int64_t dim = model.net->descriptor_size();
  VisualMap map(arch, model_fingerprint(*model.net), dim, model.meta.class_names);
  Rng rng(seed + 2);
  std::vector<float> d(static_cast<size_t>(dim));
  for (int64_t i = 0; i < map_size; ++i) {
    for (float& v : d) v = rng.uniform(0.0f, 1.0f);
    map.add(MapEntry{.image = "map" + std::to_string(i), .room = static_cast<int>(i % rooms),
                     .x = static_cast<float>(i), .y = 0.0f},
            d.data());
  }
  Localizer loc(std::move(model), std::move(map));
  // A batch of one, as Localizer::localize(Image) hands the network its own input buffer: a [3, H, W] tensor
  // would be copied into that buffer first (0.8 MB, ~0.03 ms), which is neither network nor search.
  const Tensor x = Tensor::uniform({1, 3, height, width}, rng, 0.0f, 1.0f);
  for (int i = 0; i < warmup; ++i) loc.localize_tensor(x);
  std::vector<double> net_ms, search_ms, total_ms;
  for (int i = 0; i < runs; ++i) {
    const Localization r = loc.localize_tensor(x);
    net_ms.push_back(r.network_ms);
    search_ms.push_back(r.search_ms);
    total_ms.push_back(r.network_ms + r.search_ms);
  }
  const int64_t per_room = (map_size + rooms - 1) / rooms;
  if (p.flag("json")) {
    nlohmann::ordered_json j;
    j["arch"] = arch;
    j["threads"] = num_threads();
    j["isa"] = kernels::isa_name(kernels::active_isa());
    j["precision"] = kernels::precision_name(kernels::packing_precision());
    j["map_size"] = map_size;
    j["rooms"] = rooms;
    j["descriptor_size"] = dim;
    j["runs"] = runs;
    j["network_median_ms"] = median_of(net_ms);
    j["search_median_ms"] = median_of(search_ms);
    j["median_ms"] = median_of(total_ms);
    j["min_ms"] = *std::min_element(total_ms.begin(), total_ms.end());
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("%s  input 3x%dx%d  threads %d  %s  map %lld images in %d rooms (about %lld per room), descriptor %lld\n",
                arch.c_str(), height, width, num_threads(), kernels::precision_name(kernels::packing_precision()),
                static_cast<long long>(map_size), rooms,
                static_cast<long long>(per_room), static_cast<long long>(dim));
    std::printf("  per query, median of %d: network %.3f ms + search %.3f ms = %.3f ms\n", runs, median_of(net_ms),
                median_of(search_ms), median_of(total_ms));
  }
  return 0;
}

}  // namespace omniloc::cli
