#include "models/flops.h"

#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "engine/autograd.h"
#include "layers/layer_trace.h"
#include "layers/squeeze_excitation.h"

namespace omniloc {

namespace {

class EventLog : public layer_trace::Recorder {
 public:
  void on_layer(const layer_trace::LayerEvent& e) override { events.push_back(e); }
  std::vector<layer_trace::LayerEvent> events;
};

// features.N for torchvision's Sequential trunks, else the top-level member (layer3, fc, classifier, ...).
std::string stage_of(const std::string& name) {
  if (name.empty()) return "(root)";
  const auto first = name.find('.');
  const std::string top = name.substr(0, first);
  if (top == "features" && first != std::string::npos) {
    const auto second = name.find('.', first + 1);
    return name.substr(0, second);
  }
  return top;
}

const char* const kKinds[] = {"standard", "pointwise", "depthwise", "grouped", "se", "linear"};

void add_to(std::vector<std::pair<std::string, int64_t>>& list, const std::string& key, int64_t v) {
  for (auto& [k, total] : list)
    if (k == key) {
      total += v;
      return;
    }
  list.emplace_back(key, v);
}

std::string with_commas(int64_t v) {
  std::string s = std::to_string(v < 0 ? -v : v);
  for (int i = static_cast<int>(s.size()) - 3; i > 0; i -= 3) s.insert(static_cast<size_t>(i), ",");
  return v < 0 ? "-" + s : s;
}

std::string giga(int64_t v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3f G", static_cast<double>(v) / 1e9);
  return buf;
}

std::string mib(int64_t bytes) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f MiB", static_cast<double>(bytes) / (1024.0 * 1024.0));
  return buf;
}

}  // namespace

std::string parent_of(const std::string& name) {
  const auto dot = name.rfind('.');
  return dot == std::string::npos ? std::string() : name.substr(0, dot);
}

std::string conv_kind(const layer_trace::LayerEvent& e, const Module* parent) {
  if (parent != nullptr && dynamic_cast<const SqueezeExcitation*>(parent) != nullptr) return "se";
  const Shape& w = e.weight_shape;  // [Cout, Cin/G, Kh, Kw]
  if (e.groups == 1) return (w[2] == 1 && w[3] == 1) ? "pointwise" : "standard";
  return w[1] == 1 ? "depthwise" : "grouped";
}

int64_t count_parameters(Module& net) {
  int64_t n = 0;
  for (auto& [name, t] : net.named_parameters()) n += t->numel();
  return n;
}

FlopReport analyze_flops(Backbone& net, const FlopOptions& options) {
  if (options.batch <= 0 || options.height <= 0 || options.width <= 0)
    throw std::invalid_argument("analyze_flops: batch, height and width must be positive, got " +
                                std::to_string(options.batch) + "x3x" + std::to_string(options.height) + "x" +
                                std::to_string(options.width));
  FlopReport r;
  r.arch = net.arch();
  r.num_classes = net.num_classes();
  r.input_shape = {options.batch, 3, options.height, options.width};
  r.params = count_parameters(net);

  std::map<const Module*, std::string> names;
  std::map<std::string, Module*> by_name;
  for (auto& [name, m] : net.named_modules()) {
    names.emplace(m, name);
    by_name.emplace(name, m);
  }
  std::map<std::string, int64_t> own_params;  // module name -> parameters registered on it directly
  for (auto& [name, t] : net.named_parameters()) {
    own_params[parent_of(name)] += t->numel();
    add_to(r.params_by_stage, stage_of(parent_of(name)), t->numel());
  }

  // The dry run: training mode (so BatchNorms run and report), no tape, no conv/linear kernels; the
  // model's mode, BN statistics and random stream are put back afterwards.
  const bool was_training = net.is_training();
  std::vector<std::pair<Tensor*, Tensor>> saved_buffers;
  for (auto& [name, t] : net.named_buffers()) saved_buffers.emplace_back(t, t->clone());
  const Rng saved_rng = net.random();
  EventLog log;
  release_cached_storage();
  const size_t storage_before = storage_bytes_in_use();
  reset_storage_peak();
  try {
    net.train(true);
    NoGradGuard no_grad;
    layer_trace::TraceScope scope(log, /*shape_only=*/true);
    Tensor x = Tensor::zeros(r.input_shape);
    net.forward(x);
  } catch (...) {
    for (auto& [t, v] : saved_buffers) t->copy_(v);
    net.random() = saved_rng;
    net.train(was_training);
    throw;
  }
  r.peak_storage_bytes = static_cast<int64_t>(storage_bytes_peak() - storage_before);
  for (auto& [t, v] : saved_buffers) t->copy_(v);
  net.random() = saved_rng;
  net.train(was_training);

  for (const char* k : kKinds) r.macs_by_kind.emplace_back(k, 0);
  for (const auto& e : log.events) {
    LayerRecord rec;
    auto it = names.find(e.module);
    rec.name = it != names.end() ? it->second : "?";
    rec.type = e.type;
    rec.stage = stage_of(rec.name);
    rec.output_shape = e.output_shape;
    rec.macs = e.macs;
    rec.output_bytes = shape_numel(e.output_shape) * static_cast<int64_t>(sizeof(float));
    const bool norm = e.type == "BatchNorm2d" || e.type == "LayerNorm" || e.type == "LayerNorm2d";
    if (e.type == "Conv2d" || e.type == "Linear" || norm) {
      auto p = own_params.find(rec.name);
      rec.params = p != own_params.end() ? p->second : 0;
    }
    if (e.type == "Conv2d") {
      auto parent = by_name.find(parent_of(rec.name));
      rec.kind = conv_kind(e, parent != by_name.end() ? parent->second : nullptr);
    } else if (e.type == "Linear") {
      rec.kind = "linear";
    }
    if (!rec.kind.empty()) {
      r.macs += e.macs;
      add_to(r.macs_by_kind, rec.kind, e.macs);
      add_to(r.macs_by_stage, rec.stage, e.macs);
    }
    if (e.type == "BatchNorm2d") r.batch_norm_elements += shape_numel(e.output_shape);
    if (e.type == "LayerNorm" || e.type == "LayerNorm2d") r.layer_norm_elements += shape_numel(e.output_shape);
    if (e.type == "AdaptiveAvgPool2d") r.avg_pool_input_elements += shape_numel(e.input_shape);
    // Dropout and StochasticDepth are identities at inference: they allocate nothing there.
    if (e.type != "Dropout" && e.type != "StochasticDepth") r.activation_bytes += rec.output_bytes;
    r.layers.push_back(std::move(rec));
  }
  r.flops = 2 * r.macs;
  r.fvcore_train_macs = r.macs + 5 * r.batch_norm_elements + 5 * r.layer_norm_elements + r.avg_pool_input_elements;
  r.fvcore_eval_macs = r.macs + 2 * r.batch_norm_elements + 5 * r.layer_norm_elements + r.avg_pool_input_elements;
  return r;
}

std::string format_flop_report(const FlopReport& r, bool per_layer) {
  std::ostringstream o;
  o << r.arch << ", " << r.num_classes << " classes, input " << shape_to_string(r.input_shape) << "\n";
  o << "convention: MACs = multiply-accumulates of Conv2d and Linear (out_elems x Cin/groups x Kh x Kw, no "
       "bias);\n            FLOPs = 2 x MACs. The paper's \"FLOPs\" column is MACs, counted with fvcore's "
       "rules\n            on a model in training mode (the fvcore train-mode line).\n";
  char line[256];
  std::snprintf(line, sizeof line, "%-34s %s (%.1f M)\n", "params", with_commas(r.params).c_str(),
                static_cast<double>(r.params) / 1e6);
  o << line;
  auto row = [&](const char* label, int64_t v) {
    std::snprintf(line, sizeof line, "%-34s %-12s (%s)\n", label, giga(v).c_str(), with_commas(v).c_str());
    o << line;
  };
  row("MACs (conv + linear)", r.macs);
  row("FLOPs = 2 x MACs", r.flops);
  row("fvcore train-mode (paper's digits)", r.fvcore_train_macs);
  row("fvcore eval-mode", r.fvcore_eval_macs);
  std::snprintf(line, sizeof line, "  (fvcore = MACs + 5/BN element [2 in eval] + 5/LN element + 1/avg-pool input; "
                "BN %s, LN %s, pool %s elements)\n", with_commas(r.batch_norm_elements).c_str(),
                with_commas(r.layer_norm_elements).c_str(), with_commas(r.avg_pool_input_elements).c_str());
  o << line << "MACs by kind:\n";
  for (const auto& [k, v] : r.macs_by_kind) {
    std::snprintf(line, sizeof line, "  %-12s %10.4f G\n", k.c_str(), static_cast<double>(v) / 1e9);
    o << line;
  }
  o << "MACs by stage:\n";
  for (const auto& [k, v] : r.macs_by_stage) {
    std::snprintf(line, sizeof line, "  %-12s %10.4f G\n", k.c_str(), static_cast<double>(v) / 1e9);
    o << line;
  }
  o << "activation memory: " << mib(r.activation_bytes) << " (sum of every layer output, float32); engine "
    << "storage peak of the dry run " << mib(r.peak_storage_bytes) << "\n";
  if (per_layer) {
    std::snprintf(line, sizeof line, "\n%-36s %-18s %-22s %12s %16s\n", "layer (state_dict name)", "type",
                  "output shape", "params", "MACs");
    o << line;
    for (const auto& l : r.layers) {
      std::snprintf(line, sizeof line, "%-36s %-18s %-22s %12s %16s\n", l.name.empty() ? "(root)" : l.name.c_str(),
                    (l.kind.empty() ? l.type : l.type + "/" + l.kind).c_str(),
                    shape_to_string(l.output_shape).c_str(), l.params ? with_commas(l.params).c_str() : "-",
                    l.macs ? with_commas(l.macs).c_str() : "-");
      o << line;
    }
  }
  return o.str();
}

std::string flop_report_json(const FlopReport& r, bool per_layer) {
  nlohmann::ordered_json j;
  j["arch"] = r.arch;
  j["num_classes"] = r.num_classes;
  j["input_shape"] = r.input_shape;
  j["convention"] = "macs: Conv2d+Linear multiply-accumulates, out_elems*Cin/groups*Kh*Kw, no bias; "
                    "flops = 2*macs; fvcore_train_macs = macs + 5*BN elems + 5*LN elems + avg-pool input elems "
                    "(the paper's column); fvcore_eval_macs uses 2*BN elems";
  j["params"] = r.params;
  j["macs"] = r.macs;
  j["flops"] = r.flops;
  j["fvcore_train_macs"] = r.fvcore_train_macs;
  j["fvcore_eval_macs"] = r.fvcore_eval_macs;
  j["batch_norm_elements"] = r.batch_norm_elements;
  j["layer_norm_elements"] = r.layer_norm_elements;
  j["avg_pool_input_elements"] = r.avg_pool_input_elements;
  for (const auto& [k, v] : r.macs_by_kind) j["by_kind"][k] = v;
  for (const auto& [k, v] : r.macs_by_stage) j["by_stage"][k] = v;
  for (const auto& [k, v] : r.params_by_stage) j["params_by_stage"][k] = v;
  j["activation_bytes"] = r.activation_bytes;
  j["peak_storage_bytes"] = r.peak_storage_bytes;
  if (per_layer) {
    j["layers"] = nlohmann::ordered_json::array();
    for (const auto& l : r.layers)
      j["layers"].push_back({{"name", l.name}, {"type", l.type}, {"kind", l.kind}, {"stage", l.stage},
                             {"output_shape", l.output_shape}, {"params", l.params}, {"macs", l.macs},
                             {"output_bytes", l.output_bytes}});
  }
  return j.dump(2);
}

}  // namespace omniloc
