// Hierarchical localization, the API a robot embeds:
//
//   omniloc::Localizer loc("model.safetensors", "map.safetensors");   // load once
//   omniloc::Localization r;                                           // reused across calls
//   omniloc::Image pano = omniloc::read_image("query.jpeg");           // a 512x128 panorama
//   loc.localize(pano, r);                                             // then call per image
//   // r.room_name, r.x, r.y, r.distance, r.network_ms, r.search_ms
//
// Coarse step: the room with the highest softmax score. Fine step: the nearest map descriptor (exact L2) among
// that room's map images, or among all of them with `global_search`.
//
// Memory: the constructor checks the map's fingerprint of the weights, then prepares the network for
// inference only (Module::prepare_inference: weights packed once, the plain copies they replace released),
// so the process holds about one copy of the weights; network() is then forward-only.
//
// Real time: localize(image, out) makes no heap allocation at all once warm (after the first two calls), for
// every registered backbone, when the image is at the model's input size: shapes are inline, tensor headers
// and storages come from free lists, activations from the storage cache, kernel scratch is per thread, and
// `out` keeps its strings' and vector's capacity (tests/localization/test_localizer_alloc.cpp counts
// operator new). A panorama of another size is resized first into a buffer the localizer keeps (no allocation
// either once it has seen that size). The returning localize(image) allocates its result.
#pragma once

#include <string>
#include <vector>

#include "imaging/image.h"
#include "localization/visual_map.h"
#include "models/model_file.h"

namespace omniloc {

struct Localization {
  int room = -1;
  std::string room_name;
  float probability = 0;     // softmax score of `room`
  int64_t map_index = -1;    // the retrieved map image
  std::string map_image;
  float x = 0, y = 0;        // its position: the estimate
  float distance = 0;        // descriptor distance to it
  double network_ms = 0, search_ms = 0;
  std::vector<float> probabilities;  // all rooms
};

struct LocalizerOptions {
  bool global_search = false;
};

// A fingerprint of a model's weights (FNV-1a over every tensor, in state_dict order): maps record the model
// that built them, and a localizer refuses a map built with another.
std::string model_fingerprint(Backbone& net);

class Localizer {
 public:
  Localizer(const std::string& model_path, const std::string& map_path, LocalizerOptions options = {});
  Localizer(LoadedModel model, VisualMap map, LocalizerOptions options = {});

  // The image is resized to the model's input size if it differs.
  Localization localize(const Image& panorama);
  // The same into `out`, reusing its strings' and vector's capacity: the real-time form (see above).
  void localize(const Image& panorama, Localization& out);
  // x: [3, H, W] or [1, 3, H, W] at the model's input size, already normalised as the model expects.
  Localization localize_tensor(const Tensor& x);
  void localize_tensor(const Tensor& x, Localization& out);

  const ModelMetadata& model_metadata() const { return model_.meta; }
  const VisualMap& map() const { return map_; }
  Backbone& network() { return *model_.net; }
  Normalization normalization() const;

 private:
  LoadedModel model_;
  VisualMap map_;
  LocalizerOptions options_;
  Tensor input_;  // [1, 3, H, W], reused
  Image resized_;
};

// Descriptors and logits of a batch of images in eval mode, no gradient.
BackboneOutput describe_batch(Backbone& net, const Tensor& batch);

}  // namespace omniloc
