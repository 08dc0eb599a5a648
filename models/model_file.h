// The omniloc model file: a standard .safetensors whose tensor names are torchvision's state_dict keys,
// unchanged (PyTorch can load it back), with __metadata__ describing how to use it:
//   omniloc.format       "1"
//   omniloc.arch         torchvision name, e.g. "mobilenet_v3_large"
//   omniloc.num_classes  "9"
//   omniloc.class_names  JSON array of strings, e.g. ["1PO-A", "2PO1-A", ...]
//   omniloc.input_size   "3x128x512" (C x H x W)
//   omniloc.normalization  "none" (RGB / 255, the paper's) or "imagenet" (mean/std after / 255)
// BatchNorm is stored unfolded; folding happens at load time for inference.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "models/backbone.h"

namespace omniloc {

struct ModelMetadata {
  std::string arch;
  int num_classes = 9;
  std::vector<std::string> class_names = {};  // empty, or num_classes entries
  int input_height = 128;
  int input_width = 512;
  std::string normalization = "none";
  std::map<std::string, std::string> extra = {};  // any other metadata, kept verbatim
};

struct LoadedModel {
  std::unique_ptr<Backbone> net;
  ModelMetadata meta;
};

// Reads and validates an omniloc model (every key present, none unexpected, every shape right), builds the
// backbone and loads the weights; the backbone is returned in eval mode. Errors name the file.
LoadedModel load_model(const std::string& path);
// Writes atomically (temporary file, then rename).
void save_model(const std::string& path, Backbone& net, const ModelMetadata& meta);

// The __metadata__ strings <-> ModelMetadata (validated; errors name `path`). Unknown keys go to/come from extra.
ModelMetadata parse_model_metadata(const std::map<std::string, std::string>& meta, const std::string& path);
std::map<std::string, std::string> model_metadata_strings(const ModelMetadata& meta);

}  // namespace omniloc
