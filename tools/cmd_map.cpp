// `omniloc map`: the visual map, the descriptors of every map image with their positions.
#include <cstdio>

#include "engine/threading.h"
#include "localization/pipeline.h"
#include "tools/cli.h"
#include "tools/progress.h"

namespace {

using namespace omniloc;

const char* kUsage = R"(usage: omniloc map --model MODEL.safetensors --images ROOT/TrainingBaseline --out MAP.safetensors
                   [--batch 16] [--threads T] [--precision fp32|bf16] [--winograd on|lean|off] [--int8-linear]

Computes the global descriptor (the flattened global-average-pool output) of every image of the map set (a
prepared split folder, or a CSV manifest) and writes them with their positions, rooms and file names into a
versioned, checksummed map file. The map remembers the model that built it: localizing with another model is
refused. --precision, --winograd and --int8-linear as for omniloc infer.)";

int run_map(const std::vector<std::string>& args) {
  cli::ArgParser a(args, {"model", "images", "out", "batch", "threads", "precision", "winograd"}, {"int8-linear"});
  if (!a.positionals().empty()) throw cli::UsageError("unexpected argument '" + a.positionals()[0] + "'");
  cli::apply_threads(a);
  cli::apply_precision(a);
  cli::apply_winograd(a);
  cli::apply_int8_linear(a);
  const std::string model_path = a.required("model"), images = a.required("images"), out = a.required("out");
  const int batch = a.get_int("batch", 16);
  if (batch < 1) throw cli::UsageError("--batch must be positive");
  LoadedModel model = load_model(model_path);
  const std::vector<std::string> rooms = model_room_names(model.meta);
  DatasetOptions opt;
  opt.room_names = &rooms;
  opt.allow_empty_rooms = true;
  const Dataset data = load_dataset(images, opt);
  cli::ProgressLine line;
  const VisualMap map = build_visual_map(*model.net, model.meta, data, batch, [&](size_t done, size_t total) {
    line.update("describing " + std::to_string(done) + "/" + std::to_string(total) + " " +
                    cli::progress_bar(static_cast<double>(done) / std::max<size_t>(total, 1)),
                done == total);
  });
  map.save(out);
  std::printf("map of %zu images (%lld-D descriptors, %zu rooms) written to %s\n", map.size(),
              static_cast<long long>(map.descriptor_size()), map.room_names().size(), out.c_str());
  return 0;
}

const cli::Command kMap{{"map", "build the visual map: descriptors and positions of the map images", kUsage, run_map}};

}  // namespace
