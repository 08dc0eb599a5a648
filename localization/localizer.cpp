#include "localization/localizer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include "engine/autograd.h"
#include "imaging/resize.h"

namespace omniloc {

namespace {
double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}
}  // namespace

std::string model_fingerprint(Backbone& net) {
  uint64_t h = fnv1a64(net.arch().data(), net.arch().size());
  for (auto& [name, t] : net.named_tensors()) {
    h = fnv1a64(name.data(), name.size(), h);
    const Tensor c = t->contiguous();
    h = fnv1a64(c.data(), sizeof(float) * static_cast<size_t>(c.numel()), h);
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

BackboneOutput describe_batch(Backbone& net, const Tensor& batch) {
  NoGradGuard no_grad;
  return net.forward(batch);
}

Localizer::Localizer(const std::string& model_path, const std::string& map_path, LocalizerOptions options)
    : Localizer(load_model(model_path), VisualMap::load(map_path), options) {}

Localizer::Localizer(LoadedModel model, VisualMap map, LocalizerOptions options)
    : model_(std::move(model)), map_(std::move(map)), options_(options) {
  if (!model_.net) throw std::invalid_argument("Localizer: no model");
  if (model_.net->inference_only())
    throw std::invalid_argument("Localizer: the network was prepared for inference already, so its fingerprint "
                                "cannot be checked against the map; pass it before prepare_inference()");
  model_.net->eval();
  if (map_.arch() != model_.meta.arch)
    throw std::invalid_argument("the map was built with a " + map_.arch() + " model, this model is " +
                                model_.meta.arch);
  const std::string fp = model_fingerprint(*model_.net);
  if (map_.model_fingerprint() != fp)
    throw std::invalid_argument("the map was built with another model (fingerprint " + map_.model_fingerprint() +
                                ", this model " + fp + "): rebuild it with `omniloc map`");
  // From here on the network only runs forward: pack its weights and release the plain copies (after the
  // fingerprint, which reads them). A network that was prepared already must come with its fingerprint.
  model_.net->prepare_inference();
  if (map_.descriptor_size() != model_.net->descriptor_size())
    throw std::invalid_argument("map descriptor size " + std::to_string(map_.descriptor_size()) +
                                " != model descriptor size " + std::to_string(model_.net->descriptor_size()));
  if (map_.room_names().size() != static_cast<size_t>(model_.net->num_classes()))
    throw std::invalid_argument("the map has " + std::to_string(map_.room_names().size()) + " rooms, the model " +
                                std::to_string(model_.net->num_classes()) + " classes");
  input_ = Tensor::empty({1, 3, model_.meta.input_height, model_.meta.input_width});
}

Normalization Localizer::normalization() const {
  return model_.meta.normalization == "imagenet" ? Normalization::ImageNet : Normalization::None;
}

Localization Localizer::localize(const Image& panorama) {
  Localization r;
  localize(panorama, r);
  return r;
}

void Localizer::localize(const Image& panorama, Localization& out) {
  const int w = model_.meta.input_width, h = model_.meta.input_height;
  const Image* src = &panorama;
  if (panorama.width != w || panorama.height != h) {
    resize_bilinear_into(panorama, w, h, resized_);
    src = &resized_;
  }
  image_to_tensor_into(*src, normalization(), input_.data());
  localize_tensor(input_, out);
}

Localization Localizer::localize_tensor(const Tensor& x) {
  Localization r;
  localize_tensor(x, r);
  return r;
}

void Localizer::localize_tensor(const Tensor& x, Localization& r) {
  const auto t0 = std::chrono::steady_clock::now();
  const bool one_image = (x.dim() == 3 && x.size(0) == 3 && x.size(1) == model_.meta.input_height &&
                          x.size(2) == model_.meta.input_width) ||
                         (x.dim() == 4 && x.size(0) == 1 && x.size(1) == 3 &&
                          x.size(2) == model_.meta.input_height && x.size(3) == model_.meta.input_width);
  if (!one_image)
    throw std::invalid_argument("localize: expected one image of shape [3, " +
                                std::to_string(model_.meta.input_height) + ", " +
                                std::to_string(model_.meta.input_width) + "], got " + shape_to_string(x.shape()));
  // The batch of one: the caller's tensor itself when it is the reused input buffer (or already [1, 3, H, W]
  // and contiguous), else a copy into that buffer, so a warm call builds no new tensor here.
  const Tensor* batch = &x;
  if (x.dim() == 3 || !x.is_contiguous()) {
    if (!x.same_as(input_)) {
      if (x.is_contiguous()) std::copy(x.data(), x.data() + x.numel(), input_.data());
      else input_.copy_(x.dim() == 4 ? x : x.contiguous().view(input_.shape()));
    }
    batch = &input_;
  }
  const BackboneOutput out = describe_batch(*model_.net, *batch);
  r.network_ms = ms_since(t0);

  const auto t1 = std::chrono::steady_clock::now();
  const int64_t c = out.logits.size(1);
  const float* logits = out.logits.data();
  const float top = *std::max_element(logits, logits + c);
  r.probabilities.resize(c);  // reuses the capacity of a Localization passed in again
  double z = 0;
  for (int64_t i = 0; i < c; ++i) z += std::exp(static_cast<double>(logits[i]) - top);
  for (int64_t i = 0; i < c; ++i) r.probabilities[i] = static_cast<float>(std::exp(logits[i] - top) / z);
  r.room = static_cast<int>(std::max_element(logits, logits + c) - logits);
  r.probability = r.probabilities[r.room];
  // assign() copies into the string's existing buffer when it is large enough.
  if (r.room < static_cast<int>(map_.room_names().size())) r.room_name.assign(map_.room_names()[r.room]);
  else r.room_name.clear();
  MapMatch m = map_.nearest(out.descriptor.data(), options_.global_search ? -1 : r.room);
  // A room with no map images (possible with a map built from a subset) falls back to the whole map.
  if (m.index < 0) m = map_.nearest(out.descriptor.data(), -1);
  r.map_index = -1;
  r.map_image.clear();
  r.x = r.y = r.distance = 0;
  if (m.index >= 0) {
    const MapEntry& e = map_.entries()[m.index];
    r.map_index = m.index;
    r.map_image.assign(e.image);
    r.x = e.x;
    r.y = e.y;
    r.distance = m.distance;
  }
  r.search_ms = ms_since(t1);
}

}  // namespace omniloc
