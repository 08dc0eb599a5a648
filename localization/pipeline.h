// The paper's method as reusable steps, shared by the CLI commands (train, map, eval), `omniloc demo` and
// `omniloc experiment`: train a backbone on a prepared dataset, build the visual map, evaluate per condition.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "localization/dataset.h"
#include "localization/evaluate.h"
#include "localization/trainer.h"
#include "localization/visual_map.h"
#include "models/model_file.h"

namespace omniloc {

struct TrainJob {
  std::string data_root;                      // the prepared layout, or use train_path/val_path directly
  std::string train_set = "TrainingBaseline"; // relative to data_root (e.g. TrainingDA/DA4), or a CSV manifest
  std::string val_set = "Validation";
  std::string arch;                           // with `scratch`; else taken from the init model
  std::string init_model;                     // an omniloc model (e.g. converted ImageNet weights)
  bool scratch = false;
  int input_height = 128, input_width = 512;  // for --scratch; an init model brings its own
  TrainOptions options;
  std::string out_model;                      // the best model; MODEL.ckpt.safetensors and MODEL.train.jsonl beside it
};

std::string checkpoint_path_for(const std::string& model_path);
std::string training_log_path_for(const std::string& model_path);

struct TrainJobResult {
  TrainResult result;
  ModelMetadata meta;
};

TrainJobResult run_training(const TrainJob& job, const std::function<void(const TrainProgress&)>& on_progress = {},
                            const std::function<void(const EpochRecord&)>& on_epoch = {});

// Resolves a split name against the data root: ROOT/<split> if it exists, else the path itself.
std::string resolve_split(const std::string& data_root, const std::string& split);

// Descriptors of every image of `images` (eval mode, batches of `batch`), labelled by the model's rooms.
VisualMap build_visual_map(Backbone& net, const ModelMetadata& meta, const Dataset& images, int batch = 16,
                           const std::function<void(size_t, size_t)>& on_progress = {});

// The model's room list: its class names, or room0..roomN-1 when the file has none.
std::vector<std::string> model_room_names(const ModelMetadata& meta);

struct EvalJob {
  std::string model_path, map_path, data_root, out_dir;
  std::vector<std::string> conditions = {"TestCloudy", "TestNight", "TestSunny"};
  bool global_search = false;
  bool write_html = true;
  std::string training_log;  // default: next to the model
};

EvaluationResult run_evaluation(const EvalJob& job, const std::function<void(size_t, size_t)>& on_query = {});

}  // namespace omniloc
