// Checkpoint -> omniloc model (models/model_file.h): reads any checkpoint read_checkpoint() understands,
// checks every key and shape against the torchvision architecture, optionally replaces the classifier head
// with a fresh, seeded one (torchvision's init via Backbone::reset_classifier), and writes the model file.
//
//   ConvertOptions o{.arch = "resnet152", .input = "resnet152-f82ba261.pth", .output = "r152.safetensors",
//                    .num_classes = 9};
//   ConvertReport r = convert_checkpoint(o);   // r.head_replaced: the ImageNet head became a 9-way one
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "engine/safetensors.h"

namespace omniloc::convert {

struct ConvertOptions {
  std::string arch;
  std::string input;
  std::string output;
  int num_classes = 0;                   // 0: keep the checkpoint's (or class_names.size() if names are given)
  std::vector<std::string> class_names;  // optional, num_classes entries
  int input_height = 128;
  int input_width = 512;
  std::string normalization = "none";
  DType dtype = DType::F32;  // F32, F16 or BF16 for the float tensors; num_batches_tracked stays I64
  uint64_t seed = 0;         // for a replaced head
};

struct ConvertReport {
  std::string format;          // checkpoint_format_name()
  bool whole_model = false;
  int checkpoint_classes = 0;  // rows of the checkpoint's classifier
  int num_classes = 0;
  bool head_replaced = false;
  size_t tensors = 0;
  int64_t parameters = 0;      // float elements written
  std::vector<std::string> counters_added;  // num_batches_tracked absent from an old checkpoint (set to 0)
};

// Throws CheckpointError / SafetensorsError for bad files, std::invalid_argument for bad options and for a
// checkpoint that does not match the architecture (the message lists every missing, unexpected and
// mis-shaped key).
ConvertReport convert_checkpoint(const ConvertOptions& options);

}  // namespace omniloc::convert
