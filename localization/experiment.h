// `omniloc experiment`: the paper's grid, backbones x training sets x test conditions, trained and evaluated
// one after another. Each run lives in OUT/<arch>/<training set>/ (model, checkpoint, map, eval/); a run whose
// eval/results.json exists is skipped and an interrupted training resumes from its checkpoint, so the whole
// grid can be stopped and restarted at will. At the end: the paper's tables (room accuracy and MAE by backbone
// and condition; by augmentation set) as Markdown and CSV, and one HTML report for the grid.
//
// Config (JSON):
//   { "data": "ROOT",                                   // the prepared layout
//     "backbones": [ {"arch": "mobilenet_v3_large", "init": "mnv3_imagenet_9.safetensors"},
//                    {"arch": "resnet152", "scratch": true} ],
//     "train_sets": ["TrainingBaseline", "TrainingDA/DA4"],
//     "conditions": ["TestCloudy", "TestNight", "TestSunny"],
//     "map_set": "TrainingBaseline",
//     "train": {"epochs": 30, "batch": 16, "lr": 0.001, "momentum": 0.9, "weight_decay": 0, "seed": 0,
//               "bn_recalibrate": true},
//     "input": {"height": 128, "width": 512} }
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "localization/pipeline.h"

namespace omniloc {

struct ExperimentBackbone {
  std::string arch;
  std::string init;  // omniloc model to start from; empty with scratch
  bool scratch = false;
};

struct ExperimentConfig {
  std::string data_root;
  std::vector<ExperimentBackbone> backbones;
  std::vector<std::string> train_sets = {"TrainingBaseline"};
  std::vector<std::string> conditions = {"TestCloudy", "TestNight", "TestSunny"};
  std::string map_set = "TrainingBaseline";
  std::string val_set = "Validation";
  TrainOptions train;
  int input_height = 128, input_width = 512;
};

// Parses and checks a config; errors name the file and the field.
ExperimentConfig parse_experiment_config(const std::string& json_text, const std::string& name_for_errors);
ExperimentConfig load_experiment_config(const std::string& path);

struct ExperimentRun {
  std::string arch, train_set, dir;
  bool skipped = false;  // results were already there
  std::map<std::string, ErrorStats> stats;  // per condition and "all"
};

struct ExperimentEvents {
  std::function<void(const std::string&)> message;
  std::function<void(const TrainProgress&)> train_progress;
  std::function<void(const EpochRecord&)> epoch_done;
};

std::vector<ExperimentRun> run_experiment(const ExperimentConfig& config, const std::string& out_dir,
                                          const ExperimentEvents& events = {});

// The tables, from the runs' results (also used on a finished grid).
std::string experiment_tables_markdown(const ExperimentConfig& config, const std::vector<ExperimentRun>& runs);
void write_experiment_outputs(const ExperimentConfig& config, const std::vector<ExperimentRun>& runs,
                              const std::string& out_dir);

// "TrainingDA/DA4" -> "TrainingDA_DA4": a folder name for a training set.
std::string run_folder_name(const std::string& train_set);

}  // namespace omniloc
