#include "weights_converter/converter.h"

#include <stdexcept>

#include "models/backbone.h"
#include "models/model_file.h"
#include "models/state_dict.h"
#include "weights_converter/checkpoint.h"

namespace omniloc::convert {

namespace {

bool under(const std::string& name, const std::string& prefix) {
  return name.size() > prefix.size() && name.compare(0, prefix.size(), prefix) == 0 && name[prefix.size()] == '.';
}

}  // namespace

ConvertReport convert_checkpoint(const ConvertOptions& opt) {
  if (opt.dtype != DType::F32 && opt.dtype != DType::F16 && opt.dtype != DType::BF16)
    throw std::invalid_argument("convert: --dtype must be f32, f16 or bf16");
  if (opt.normalization != "none" && opt.normalization != "imagenet")
    throw std::invalid_argument("convert: --normalization must be none or imagenet, not '" + opt.normalization + "'");
  if (opt.input_height <= 0 || opt.input_width <= 0) throw std::invalid_argument("convert: bad input size");
  if (opt.num_classes < 0) throw std::invalid_argument("convert: the class count must be positive");
  if (opt.num_classes > 0 && !opt.class_names.empty() && static_cast<int>(opt.class_names.size()) != opt.num_classes)
    throw std::invalid_argument("convert: " + std::to_string(opt.class_names.size()) + " class names for " +
                                std::to_string(opt.num_classes) + " classes");

  ConvertReport report;
  Checkpoint ck = read_checkpoint(opt.input);
  report.format = checkpoint_format_name(ck.format);
  report.whole_model = ck.whole_model;

  // The checkpoint's class count is the row count of its last classifier layer.
  const std::string head = create_backbone(opt.arch, 1)->classifier_prefix();
  const RawTensor* ck_head = nullptr;
  for (const auto& [name, t] : ck.tensors)
    if (name == head + ".weight") ck_head = &t;
  if (!ck_head || ck_head->shape.size() != 2 || ck_head->shape[0] <= 0 || ck_head->shape[0] > (1 << 24))
    throw std::invalid_argument(opt.input + ": no 2-D classifier weight '" + head + ".weight' for " + opt.arch +
                                " (is --arch right?)");
  report.checkpoint_classes = static_cast<int>(ck_head->shape[0]);
  const int classes = opt.num_classes > 0           ? opt.num_classes
                      : !opt.class_names.empty() ? static_cast<int>(opt.class_names.size())
                                                 : report.checkpoint_classes;
  report.num_classes = classes;
  report.head_replaced = classes != report.checkpoint_classes;

  std::unique_ptr<Backbone> net = create_backbone(opt.arch, classes);
  SafetensorsFile weights;
  weights.tensors.reserve(ck.tensors.size());
  if (report.head_replaced) {
    // Keep everything but the old head, whose non-class dimensions must still fit; the new head comes from
    // the backbone's own seeded torchvision initialisation.
    net->reset_classifier(opt.seed);
    std::map<std::string, Tensor*> fresh;
    for (auto& [name, t] : net->named_tensors())
      if (under(name, head)) fresh[name] = t;
    for (auto& [name, t] : ck.tensors) {
      if (!under(name, head)) {
        weights.tensors.emplace_back(name, std::move(t));
        continue;
      }
      auto it = fresh.find(name);
      if (it == fresh.end()) throw std::invalid_argument(opt.input + ": unexpected classifier tensor '" + name + "'");
      Shape want = it->second->shape(), got = t.shape;
      if (!want.empty() && !got.empty()) want[0] = got[0] = 0;
      if (want != got)
        throw std::invalid_argument(opt.input + ": classifier tensor '" + name + "' " + shape_to_string(t.shape) +
                                    " does not fit " + opt.arch + "'s " + shape_to_string(it->second->shape()));
      weights.tensors.emplace_back(name, RawTensor::from_tensor(*it->second));
    }
  } else {
    for (auto& [name, t] : ck.tensors) weights.tensors.emplace_back(name, std::move(t));
  }
  ck.tensors.clear();
  ck.tensors.shrink_to_fit();

  // Every expected key present, none unexpected, every shape right (the error lists all differences).
  // Checkpoints from before PyTorch 0.4.1 have no num_batches_tracked: those counters are written as 0.
  const auto expected = expected_state_dict(*net);
  for (const auto& e : expected)
    if (e.dtype == DType::I64 && !weights.find(e.name)) report.counters_added.push_back(e.name);
  load_state_dict_from_safetensors(*net, weights,
                                   {.source = opt.input, .allow_missing_num_batches_tracked = true});
  weights = {};

  ModelMetadata meta;
  meta.arch = opt.arch;
  meta.num_classes = classes;
  meta.class_names = opt.class_names;
  meta.input_height = opt.input_height;
  meta.input_width = opt.input_width;
  meta.normalization = opt.normalization;
  if (opt.dtype == DType::F32) {
    save_model(opt.output, *net, meta);
  } else {
    // Same file as save_model writes, with the float tensors narrowed.
    SafetensorsFile out = state_dict_to_safetensors(*net, model_metadata_strings(meta));
    for (auto& [name, t] : out.tensors)
      if (t.dtype == DType::F32) t = RawTensor::from_tensor(t.to_float_tensor(), opt.dtype);
    write_safetensors(opt.output, out);
  }
  for (const auto& e : expected) {
    ++report.tensors;
    if (e.dtype != DType::I64) report.parameters += shape_numel(e.shape);
  }
  return report;
}

}  // namespace omniloc::convert
