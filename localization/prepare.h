// `omniloc prepare`: raw COLD sequences -> the authors' prepared layout.
//
//   training (cloudy) sequence --unwrap--> ROOT/TrainingBaseline/<room>/   kept ~spacing metres apart
//                                          ROOT/Validation/<room>/         one frame between each kept pair
//   each test sequence         --unwrap--> ROOT/Test{Cloudy,Night,Sunny}/<room>/   every frame, by the
//                                                                           condition word in its folder name
//
// The map is downsampled greedily along the trajectory: a frame is kept when it lies at least `spacing` from
// the last kept one. Validation takes, between each two consecutive kept frames, the frame closest to their
// midpoint, so it has the same spacing, interleaved, and shares no frame with the training set.
// Unwrapping parameters per sequence: --center/--radii if given, else <seq>/camera.json, else estimated from
// the per-pixel maximum of a dozen of the sequence's images (imaging/unwrap.h's estimate_mirror_circle).
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

#include "imaging/unwrap.h"
#include "localization/cold_sequence.h"

namespace omniloc {

struct SpacingSelection {
  std::vector<size_t> train;       // indices into the trajectory, increasing
  std::vector<size_t> validation;  // indices, increasing, disjoint from train
};
// Positions in capture order; spacing > 0.
SpacingSelection select_by_spacing(const std::vector<Pose>& trajectory, double spacing);

struct PrepareOptions {
  std::string train_sequence;
  std::vector<std::string> test_sequences;
  std::string out_root;
  double spacing = 0.2;
  std::optional<double> center_x, center_y, inner_radius, outer_radius;  // --center X,Y --radii R0,R1
  bool estimate_circle = false;  // ignore camera.json's centre and radii and estimate them
  int panorama_width = 512, panorama_height = 128;
  bool overwrite = false;  // replace existing split folders instead of refusing
};

struct PrepareSplitCount {
  std::string split;
  std::map<std::string, size_t> per_room;
  size_t total = 0;
};

struct PrepareReport {
  std::vector<PrepareSplitCount> splits;          // TrainingBaseline, Validation, then the test splits written
  std::map<std::string, UnwrapParams> unwrap_used;  // per sequence folder
  std::map<std::string, std::string> unwrap_source;  // "command line", "camera.json" or "estimated"
};

// The parameters `prepare` would use for one sequence (exposed for tests and `omniloc prepare`'s report).
UnwrapParams unwrap_params_for(const ColdSequence& sequence, const PrepareOptions& options, std::string* source);

PrepareReport prepare_dataset(const PrepareOptions& options);

}  // namespace omniloc
