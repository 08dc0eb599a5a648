#include "weights_converter/converter.h"

#include <cmath>
#include <map>
#include <memory>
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

// The classifier's state_dict prefix (classifier.6, fc, ...) is a property of the family (each family's class
// returns a constant), so it is read from the family's first, smallest registered member: building `arch`
// itself only for this would cost a second full random initialisation (convnext_large: ~5 s and 790 MB).
std::string classifier_prefix_of(const std::string& arch) {
  const auto registry = backbone_registry();
  std::string family;
  for (const auto& info : registry)
    if (info.name == arch) family = info.family;
  for (const auto& info : registry)
    if (!family.empty() && info.family == family) return create_backbone(info.name, 1)->classifier_prefix();
  return create_backbone(arch, 1)->classifier_prefix();  // unknown name: throws the registry's error
}

bool is_float_dtype(DType d) { return d == DType::F32 || d == DType::F16 || d == DType::BF16 || d == DType::F64; }
bool is_integer_dtype(DType d) {
  return d == DType::I64 || d == DType::I32 || d == DType::I16 || d == DType::I8 || d == DType::U8;
}

// True when every expected key is given (num_batches_tracked may be absent) with its shape and an acceptable
// dtype, and nothing else is: the rules of load_state_dict_from_safetensors, which is called to report the
// differences when this is false.
bool matches_exactly(const std::vector<StateEntry>& expected, const SafetensorsFile& given) {
  std::map<std::string, const RawTensor*> by_name;
  for (const auto& [name, t] : given.tensors) by_name[name] = &t;
  size_t found = 0;
  for (const auto& e : expected) {
    auto it = by_name.find(e.name);
    if (it == by_name.end()) {
      if (e.dtype != DType::I64) return false;
      continue;
    }
    ++found;
    const RawTensor& t = *it->second;
    const bool dtype_ok = e.dtype == DType::I64 ? (is_integer_dtype(t.dtype) || is_float_dtype(t.dtype))
                                                : is_float_dtype(t.dtype);
    if (t.shape != e.shape || !dtype_ok || (e.dtype == DType::I64 && t.dtype == DType::I64 && t.bytes.size() != 8))
      return false;
  }
  return found == by_name.size() && by_name.size() == given.tensors.size();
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
  const std::string head = classifier_prefix_of(opt.arch);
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

  // The network gives the expected keys, shapes and order, and a replaced head; the checkpoint's tensors are
  // written from the checkpoint itself (not copied into the network and back), so the peak memory is the
  // checkpoint's tensors plus one network, not twice the tensors plus the network.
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

  // Every expected key present, none unexpected, every shape right; otherwise the loader's error lists all
  // differences. Checkpoints from before PyTorch 0.4.1 have no num_batches_tracked: those counters are 0.
  const auto expected = expected_state_dict(*net);
  if (!matches_exactly(expected, weights)) {
    load_state_dict_from_safetensors(*net, weights, {.source = opt.input, .allow_missing_num_batches_tracked = true});
    throw std::invalid_argument(opt.input + ": the tensors do not match " + opt.arch);  // not reached
  }

  ModelMetadata meta;
  meta.arch = opt.arch;
  meta.num_classes = classes;
  meta.class_names = opt.class_names;
  meta.input_height = opt.input_height;
  meta.input_width = opt.input_width;
  meta.normalization = opt.normalization;
  // The file save_model writes (keys in the network's order, float tensors as opt.dtype, counters int64),
  // from the checkpoint's tensors: float32 ones are moved as they are, others converted.
  std::map<std::string, RawTensor*> by_name;
  for (auto& [name, t] : weights.tensors) by_name[name] = &t;
  SafetensorsFile out;
  out.metadata = model_metadata_strings(meta);
  out.tensors.reserve(expected.size());
  for (const auto& e : expected) {
    auto it = by_name.find(e.name);
    if (it == by_name.end()) {
      report.counters_added.push_back(e.name);
      out.tensors.emplace_back(e.name, int64_scalar(0));
      continue;
    }
    RawTensor& t = *it->second;
    if (e.dtype == DType::I64 && t.dtype == DType::I64) {
      out.tensors.emplace_back(e.name, std::move(t));  // exact, also above float32's 2^24
    } else if (e.dtype == DType::I64) {
      const float v = t.to_float_tensor().item();  // a counter stored as another integer or a float type
      if (!std::isfinite(v) || std::fabs(v) > 9.0e18f)
        throw std::invalid_argument(opt.input + ": counter '" + e.name + "' holds " + std::to_string(v) +
                                    ", not an int64 count");
      out.tensors.emplace_back(e.name, int64_scalar(static_cast<int64_t>(v)));
    } else if (t.dtype == opt.dtype) {
      out.tensors.emplace_back(e.name, std::move(t));
    } else {
      out.tensors.emplace_back(e.name, RawTensor::from_tensor(t.to_float_tensor(), opt.dtype));
      t = RawTensor{};
    }
  }
  net.reset();
  weights = {};
  write_safetensors(opt.output, out);
  for (const auto& e : expected) {
    ++report.tensors;
    if (e.dtype != DType::I64) report.parameters += shape_numel(e.shape);
  }
  return report;
}

}  // namespace omniloc::convert
