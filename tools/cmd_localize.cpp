// `omniloc localize`: where is the robot? Room, then position, per query image.
#include <cstdio>
#include <nlohmann/json.hpp>

#include "localization/localizer.h"
#include "tools/cli.h"

namespace {

using namespace omniloc;

const char* kUsage = R"(usage: omniloc localize --model MODEL.safetensors --map MAP.safetensors [--global] [--json]
                        [--threads T] [--precision fp32|bf16] [--winograd on|lean|off] [--int8-linear] IMAGE...

For each panorama: the predicted room with its probability (coarse step), then the nearest map image among that
room's images by exact L2 on the descriptors (fine step), its position as the estimate, and the time split into
network and search. --global searches the whole map instead of the predicted room (a baseline).
--json prints one JSON object per image (JSON lines). --precision bf16 runs the network's GEMM convolutions in
bfloat16 with FP32 accumulation (AVX512_BF16). --winograd lean: less memory for Winograd's weights, a few per
cent slower; off: the im2col GEMM; --int8-linear: the linear layers in INT8 (see omniloc infer --help).)";

int run_localize(const std::vector<std::string>& args) {
  cli::ArgParser a(args, {"model", "map", "threads", "precision", "winograd"}, {"global", "json", "int8-linear"});
  cli::apply_threads(a);
  cli::apply_precision(a);
  cli::apply_winograd(a);
  cli::apply_int8_linear(a);
  if (a.positionals().empty()) throw cli::UsageError("give at least one IMAGE");
  LocalizerOptions opt;
  opt.global_search = a.flag("global");
  Localizer loc(a.required("model"), a.required("map"), opt);
  const bool json = a.flag("json");
  for (const auto& path : a.positionals()) {
    const Image img = read_image(path);
    const Localization r = loc.localize(img);
    if (json) {
      nlohmann::json j = {{"image", path},         {"room", r.room_name},       {"room_index", r.room},
                          {"probability", r.probability}, {"map_image", r.map_image}, {"x", r.x},
                          {"y", r.y},                {"distance", r.distance},  {"network_ms", r.network_ms},
                          {"search_ms", r.search_ms}};
      std::printf("%s\n", j.dump().c_str());
    } else {
      std::printf("%s: room %s (p=%.3f), position (%.3f, %.3f) from %s, descriptor distance %.4f, %.2f ms network + "
                  "%.3f ms search\n",
                  path.c_str(), r.room_name.c_str(), r.probability, r.x, r.y, r.map_image.c_str(), r.distance,
                  r.network_ms, r.search_ms);
    }
    std::fflush(stdout);
  }
  return 0;
}

const cli::Command kLocalize{{"localize", "localize query images: room, then position from the map", kUsage,
                              run_localize}};

}  // namespace
