// `omniloc inspect FILE`: what a checkpoint or model file holds (format, tensors, shapes, dtypes, metadata,
// total parameters), read with the same safe readers as `omniloc convert`.
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>

#include "tools/cli.h"
#include "weights_converter/checkpoint.h"

namespace {

const char* const kUsage =
    "usage: omniloc inspect FILE [--json] [--summary]\n"
    "  FILE: a torch.save checkpoint (zip or legacy; state_dict or whole model), a .safetensors file or an\n"
    "  omniloc model. Prints the format, the metadata, every tensor (name, dtype, shape) and the totals.\n"
    "  --json     one JSON object {file, format, whole_model, model_class, metadata, tensors:[...], totals}\n"
    "  --summary  totals only, no per-tensor lines";

int run_inspect(const std::vector<std::string>& args) {
  omniloc::cli::ArgParser p(args, {}, {"json", "summary"});
  if (p.positionals().size() != 1) throw omniloc::cli::UsageError("expects exactly one FILE");
  const std::string path = p.positionals()[0];
  const auto ck = omniloc::convert::read_checkpoint(path);
  int64_t params = 0, bytes = 0, counters = 0;
  for (const auto& [name, t] : ck.tensors) {
    bytes += static_cast<int64_t>(t.bytes.size());
    const bool integer = t.dtype == omniloc::DType::I64 || t.dtype == omniloc::DType::I32;
    if (integer) ++counters;
    else params += t.numel();
  }
  const bool summary = p.flag("summary");
  if (p.flag("json")) {
    nlohmann::ordered_json j;
    j["file"] = path;
    j["format"] = omniloc::convert::checkpoint_format_name(ck.format);
    j["whole_model"] = ck.whole_model;
    j["model_class"] = ck.model_class;
    j["metadata"] = ck.metadata;
    if (!summary) {
      j["tensors"] = nlohmann::ordered_json::array();
      for (const auto& [name, t] : ck.tensors)
        j["tensors"].push_back({{"name", name}, {"dtype", omniloc::dtype_name(t.dtype)}, {"shape", t.shape}});
    }
    j["totals"] = {{"tensors", ck.tensors.size()}, {"float_elements", params}, {"integer_tensors", counters},
                   {"bytes", bytes}};
    std::printf("%s\n", j.dump(2).c_str());
    return 0;
  }
  std::printf("%s: %s%s%s\n", path.c_str(), omniloc::convert::checkpoint_format_name(ck.format),
              ck.whole_model ? ", whole pickled model " : "", ck.model_class.c_str());
  for (const auto& [k, v] : ck.metadata) std::printf("  metadata %s = %s\n", k.c_str(), v.c_str());
  if (!summary)
    for (const auto& [name, t] : ck.tensors)
      std::printf("  %-60s %-5s %s\n", name.c_str(), omniloc::dtype_name(t.dtype), omniloc::shape_to_string(t.shape).c_str());
  std::printf("%zu tensors, %lld parameters (non-integer elements), %lld integer tensors, %lld bytes\n",
              ck.tensors.size(), static_cast<long long>(params), static_cast<long long>(counters),
              static_cast<long long>(bytes));
  return 0;
}

const omniloc::cli::Command kInspect{{"inspect", "list the tensors, shapes, dtypes and metadata of a checkpoint or model",
                                      kUsage, run_inspect}};

}  // namespace
