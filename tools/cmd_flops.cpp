// `omniloc flops`: parameters, MACs (conv + linear), FLOPs = 2 x MACs, fvcore's counts, a breakdown by layer
// kind and stage, and activation memory, from a shape-only dry run of the backbone (no weights needed).
#include <cstdio>
#include <string>

#include "models/backbone.h"
#include "models/flops.h"
#include "tools/cli.h"

namespace {

const char* const kUsage =
    "usage: omniloc flops --arch A [--height 128 --width 512 --batch 1 --classes 9] [--json] [--layers]\n"
    "  Counts parameters and multiply-accumulates (MACs) of every Conv2d and Linear at the given input size\n"
    "  (out_elems x Cin/groups x Kh x Kw, no bias). FLOPs = 2 x MACs; the paper's \"FLOPs\" column is MACs\n"
    "  under fvcore's rules on a training-mode model (reported as fvcore_train_macs).\n"
    "  --json    one JSON object (params, macs, flops, fvcore_train_macs, by_kind, by_stage, activation_bytes)\n"
    "  --layers  add the per-layer table (state_dict name, type, output shape, params, MACs)";

int run_flops(const std::vector<std::string>& args) {
  omniloc::cli::ArgParser p(args, {"arch", "height", "width", "batch", "classes", "threads"}, {"json", "layers"});
  if (!p.positionals().empty()) throw omniloc::cli::UsageError("unexpected argument '" + p.positionals()[0] + "'");
  const std::string arch = p.required("arch");
  omniloc::FlopOptions o;
  o.height = p.get_int64("height", 128);
  o.width = p.get_int64("width", 512);
  o.batch = p.get_int64("batch", 1);
  const int classes = p.get_int("classes", 9);
  if (o.height <= 0 || o.width <= 0 || o.batch <= 0 || classes <= 0)
    throw omniloc::cli::UsageError("--height, --width, --batch and --classes must be positive");
  omniloc::cli::apply_threads(p);
  auto net = omniloc::create_backbone(arch, classes);
  const omniloc::FlopReport r = omniloc::analyze_flops(*net, o);
  const bool layers = p.flag("layers");
  const std::string text = p.flag("json") ? omniloc::flop_report_json(r, layers) : omniloc::format_flop_report(r, layers);
  std::fputs(text.c_str(), stdout);
  if (text.empty() || text.back() != '\n') std::fputc('\n', stdout);
  return 0;
}

const omniloc::cli::Command kFlops{{"flops", "parameters, MACs (FLOPs = 2 x MACs) and activation memory of a backbone",
                                    kUsage, run_flops}};

}  // namespace
