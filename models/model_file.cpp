#include "models/model_file.h"

#include <nlohmann/json.hpp>
#include <stdexcept>

#include "engine/safetensors.h"
#include "models/state_dict.h"

namespace omniloc {

namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw std::invalid_argument("model file " + path + ": " + what);
}

int parse_positive_int(const std::string& path, const std::string& key, const std::string& text) {
  size_t used = 0;
  long long v = 0;
  try {
    v = std::stoll(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || text.empty() || v <= 0 || v > 1'000'000)
    fail(path, "metadata " + key + " = '" + text + "' is not a positive integer");
  return static_cast<int>(v);
}

const std::string& required(const std::map<std::string, std::string>& meta, const std::string& path,
                            const std::string& key) {
  auto it = meta.find(key);
  if (it == meta.end()) fail(path, "metadata " + key + " is missing (not an omniloc model file?)");
  return it->second;
}

}  // namespace

ModelMetadata parse_model_metadata(const std::map<std::string, std::string>& meta, const std::string& path) {
  const std::string& format = required(meta, path, "omniloc.format");
  if (format != "1") fail(path, "omniloc.format '" + format + "' is not supported (this build reads \"1\")");
  ModelMetadata m;
  m.arch = required(meta, path, "omniloc.arch");
  m.num_classes = parse_positive_int(path, "omniloc.num_classes", required(meta, path, "omniloc.num_classes"));
  if (auto it = meta.find("omniloc.class_names"); it != meta.end() && !it->second.empty()) {
    nlohmann::json names = nlohmann::json::parse(it->second, nullptr, /*allow_exceptions=*/false);
    if (!names.is_array()) fail(path, "omniloc.class_names is not a JSON array of strings");
    for (const auto& n : names) {
      if (!n.is_string()) fail(path, "omniloc.class_names is not a JSON array of strings");
      m.class_names.push_back(n.get<std::string>());
    }
    if (!m.class_names.empty() && static_cast<int>(m.class_names.size()) != m.num_classes)
      fail(path, "omniloc.class_names has " + std::to_string(m.class_names.size()) + " names for " +
                     std::to_string(m.num_classes) + " classes");
  }
  if (auto it = meta.find("omniloc.input_size"); it != meta.end()) {
    const std::string& s = it->second;
    const size_t a = s.find('x'), b = a == std::string::npos ? a : s.find('x', a + 1);
    if (a == std::string::npos || b == std::string::npos) fail(path, "omniloc.input_size '" + s + "' is not CxHxW");
    const int c = parse_positive_int(path, "omniloc.input_size channels", s.substr(0, a));
    if (c != 3) fail(path, "omniloc.input_size '" + s + "': the backbones take 3 channels");
    m.input_height = parse_positive_int(path, "omniloc.input_size height", s.substr(a + 1, b - a - 1));
    m.input_width = parse_positive_int(path, "omniloc.input_size width", s.substr(b + 1));
  }
  if (auto it = meta.find("omniloc.normalization"); it != meta.end()) {
    if (it->second != "none" && it->second != "imagenet")
      fail(path, "omniloc.normalization '" + it->second + "' is neither \"none\" nor \"imagenet\"");
    m.normalization = it->second;
  }
  for (const auto& [k, v] : meta)
    if (k != "omniloc.format" && k != "omniloc.arch" && k != "omniloc.num_classes" && k != "omniloc.class_names" &&
        k != "omniloc.input_size" && k != "omniloc.normalization")
      m.extra[k] = v;
  return m;
}

std::map<std::string, std::string> model_metadata_strings(const ModelMetadata& meta) {
  std::map<std::string, std::string> out = meta.extra;
  out["omniloc.format"] = "1";
  out["omniloc.arch"] = meta.arch;
  out["omniloc.num_classes"] = std::to_string(meta.num_classes);
  out["omniloc.class_names"] = nlohmann::json(meta.class_names).dump();
  out["omniloc.input_size"] = "3x" + std::to_string(meta.input_height) + "x" + std::to_string(meta.input_width);
  out["omniloc.normalization"] = meta.normalization;
  return out;
}

LoadedModel load_model(const std::string& path) {
  // Tensor by tensor from the mapped file into the network (load_state_dict_from_reader): the peak is the
  // network's weights plus a page window, not the file's bytes, a float copy of them and the network.
  const SafetensorsReader file(path);
  LoadedModel out;
  out.meta = parse_model_metadata(file.metadata(), path);
  try {
    out.net = create_backbone(out.meta.arch, out.meta.num_classes);
  } catch (const std::invalid_argument& e) {
    fail(path, e.what());
  }
  load_state_dict_from_reader(*out.net, file, {.source = path});
  out.net->eval();
  return out;
}

void save_model(const std::string& path, Backbone& net, const ModelMetadata& meta) {
  if (meta.arch != net.arch())
    throw std::invalid_argument("save_model " + path + ": metadata says " + meta.arch + ", the network is " +
                                net.arch());
  if (meta.num_classes != net.num_classes())
    throw std::invalid_argument("save_model " + path + ": metadata says " + std::to_string(meta.num_classes) +
                                " classes, the network has " + std::to_string(net.num_classes()));
  if (!meta.class_names.empty() && static_cast<int>(meta.class_names.size()) != meta.num_classes)
    throw std::invalid_argument("save_model " + path + ": " + std::to_string(meta.class_names.size()) +
                                " class names for " + std::to_string(meta.num_classes) + " classes");
  write_safetensors(path, state_dict_to_safetensors(net, model_metadata_strings(meta)));
}

}  // namespace omniloc
