// `omniloc convert`: a PyTorch checkpoint (.pth zip / legacy / whole pickled model, or .safetensors) to an
// omniloc model file, with every key and shape checked against the torchvision architecture.
#include <cstdio>
#include <sstream>
#include <string>

#include "engine/safetensors.h"
#include "tools/cli.h"
#include "weights_converter/converter.h"

namespace {

const char* const kUsage =
    "usage: omniloc convert --arch A --in CHECKPOINT --out MODEL.safetensors\n"
    "         [--classes N | --class-names a,b,...] [--input-size HxW] [--normalization none|imagenet]\n"
    "         [--dtype f32|f16|bf16] [--seed S]\n"
    "  CHECKPOINT: torch.save output (zip or legacy format, a state_dict or a whole model) or .safetensors;\n"
    "  the format is detected from the file's first bytes. Nothing in the file is executed.\n"
    "  --classes N       replace the classifier head by a fresh N-way one (torchvision init, seeded by --seed)\n"
    "                    when the checkpoint has a different class count; default: the checkpoint's count\n"
    "  --class-names     comma-separated room names (sets the class count)\n"
    "  --input-size      HxW the model expects (default 128x512)\n"
    "  --normalization   none (RGB/255, the paper's; default) or imagenet\n"
    "  --dtype           f32 (default), f16 or bf16 for the float tensors";

std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  std::string item;
  std::istringstream is(s);
  while (std::getline(is, item, ',')) {
    if (item.empty()) throw omniloc::cli::UsageError("--class-names has an empty name");
    out.push_back(item);
  }
  return out;
}

int run_convert(const std::vector<std::string>& args) {
  using omniloc::cli::UsageError;
  omniloc::cli::ArgParser p(args, {"arch", "in", "out", "classes", "class-names", "input-size", "normalization",
                                   "dtype", "seed", "threads"});
  if (!p.positionals().empty()) throw UsageError("unexpected argument '" + p.positionals()[0] + "'");
  omniloc::cli::apply_threads(p);
  omniloc::convert::ConvertOptions o;
  o.arch = p.required("arch");
  o.input = p.required("in");
  o.output = p.required("out");
  o.num_classes = p.get_int("classes", 0);
  if (p.has("classes") && o.num_classes <= 0) throw UsageError("--classes must be positive");
  if (auto names = p.optional("class-names")) o.class_names = split_commas(*names);
  if (auto size = p.optional("input-size")) {
    const auto x = size->find('x');
    try {
      if (x == std::string::npos) throw std::invalid_argument("no x");
      size_t used = 0;
      o.input_height = std::stoi(size->substr(0, x), &used);
      if (used != x) throw std::invalid_argument("junk");
      o.input_width = std::stoi(size->substr(x + 1), &used);
      if (used != size->size() - x - 1) throw std::invalid_argument("junk");
    } catch (const std::exception&) {
      throw UsageError("--input-size '" + *size + "' is not HxW");
    }
    if (o.input_height <= 0 || o.input_width <= 0) throw UsageError("--input-size must be positive");
  }
  o.normalization = p.get("normalization", "none");
  if (o.normalization != "none" && o.normalization != "imagenet")
    throw UsageError("--normalization must be none or imagenet");
  const std::string dtype = p.get("dtype", "f32");
  if (dtype == "f32") o.dtype = omniloc::DType::F32;
  else if (dtype == "f16") o.dtype = omniloc::DType::F16;
  else if (dtype == "bf16") o.dtype = omniloc::DType::BF16;
  else throw UsageError("--dtype must be f32, f16 or bf16");
  const int64_t seed = p.get_int64("seed", 0);
  if (seed < 0) throw UsageError("--seed must be non-negative");
  o.seed = static_cast<uint64_t>(seed);

  const auto r = omniloc::convert::convert_checkpoint(o);
  std::printf("%s: %s%s, %zu tensors, %lld parameters\n", o.input.c_str(), r.format.c_str(),
              r.whole_model ? " (whole pickled model)" : "", r.tensors, static_cast<long long>(r.parameters));
  if (r.head_replaced)
    std::printf("classifier: the checkpoint's %d-way head replaced by a fresh %d-way one (seed %llu)\n",
                r.checkpoint_classes, r.num_classes, static_cast<unsigned long long>(o.seed));
  else
    std::printf("classifier: %d classes, from the checkpoint\n", r.num_classes);
  if (!r.counters_added.empty())
    std::printf("note: %zu num_batches_tracked counters absent from the checkpoint were written as 0\n",
                r.counters_added.size());
  std::printf("wrote %s (%s, %s)\n", o.output.c_str(), o.arch.c_str(), dtype.c_str());
  return 0;
}

const omniloc::cli::Command kConvert{{"convert", "turn a PyTorch checkpoint or .safetensors into an omniloc model",
                                      kUsage, run_convert}};

}  // namespace
