// `omniloc synth`: the synthetic building written as raw COLD sequences.
//
//   DIR/seq1_cloudy1/omni_cam/t<time>_x<x>_y<y>_a<heading>.jpeg   the training run (cloudy)
//   DIR/seq1_cloudy1/localization/places.lst                      "<file> <room>" per line
//   DIR/seq1_cloudy1/pano/<same name>.jpeg                          the renderer's own 512x128 panorama
//   DIR/seq1_cloudy1/camera.json                                    the mirror's circle (centre, radii)
//   DIR/seq1_cloudy2, seq1_night1, seq1_sunny1                      test runs on slightly different paths
//   DIR/floor_plan.png                                              the plan with the four trajectories
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "localization/synth/building.h"
#include "localization/synth/render.h"
#include "localization/synth/trajectory.h"

namespace omniloc::synth {

struct SequenceSpec {
  std::string name;  // folder name, e.g. seq1_sunny1
  Condition condition = Condition::Cloudy;
  TrajectoryOptions trajectory;
};

struct SynthOptions {
  std::string out_dir;
  uint64_t seed = 1;
  bool small = false;            // a short tour (no loops in rooms), for tests: a few seconds
  bool write_panoramas = true;   // the renderer-side panoramas in <seq>/pano/
  int jpeg_quality = 92;
};

// The four runs: cloudy1 (training, on the plan's path), cloudy2, night1, sunny1 (test, each wandering a
// little off it with its own seed, and at its own pace).
std::vector<SequenceSpec> default_sequences(const SynthOptions& options);

struct SynthSequenceResult {
  std::string name;
  size_t frames = 0;
  std::vector<size_t> frames_per_room;  // label order
  double path_length_m = 0;
};

// Renders and writes every sequence (OpenMP over frames); the output is byte-identical for a seed.
std::vector<SynthSequenceResult> generate_synthetic_building(const SynthOptions& options);

// A picture of the plan: floors in each room's colour, walls black, windows cyan, door lintels grey,
// furniture brown, lamps yellow, and each trajectory in its own colour. `pixels_per_metre` sets the scale.
Image draw_floor_plan(const Building& building, const std::vector<std::vector<TrajectoryPose>>& trajectories,
                      int pixels_per_metre = 40);

}  // namespace omniloc::synth
