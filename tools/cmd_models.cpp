// `omniloc models`: the architecture registry, one line per backbone (name, family, in-paper mark, descriptor
// size, parameters with 9 classes counted from a built network), or one JSON array with --json.
#include <cstdio>
#include <nlohmann/json.hpp>

#include "models/backbone.h"
#include "tools/cli.h"

namespace {

int64_t count_parameters(omniloc::Backbone& net) {
  int64_t n = 0;
  for (auto& [name, t] : net.named_parameters()) n += t->numel();
  return n;
}

int run_models(const std::vector<std::string>& args) {
  omniloc::cli::ArgParser parsed(args, {"classes"}, {"json"});
  if (!parsed.positionals().empty()) throw omniloc::cli::UsageError("takes no positional arguments");
  const int classes = parsed.get_int("classes", 9);
  if (classes <= 0) throw omniloc::cli::UsageError("--classes must be positive");
  nlohmann::json all = nlohmann::json::array();
  if (!parsed.flag("json"))
    std::printf("%-20s %-16s %-6s %10s %14s\n", "name", "family", "paper", "descriptor", "params");
  for (const auto& info : omniloc::backbone_registry()) {
    auto net = omniloc::create_backbone(info.name, classes);
    const int64_t params = count_parameters(*net);
    if (parsed.flag("json")) {
      all.push_back({{"name", info.name}, {"family", info.family}, {"in_paper", info.in_paper},
                     {"descriptor_size", info.descriptor_size}, {"params", params}, {"classes", classes}});
    } else {
      std::printf("%-20s %-16s %-6s %10lld %14lld\n", info.name.c_str(), info.family.c_str(),
                  info.in_paper ? "yes" : "", static_cast<long long>(info.descriptor_size),
                  static_cast<long long>(params));
      std::fflush(stdout);
    }
  }
  if (parsed.flag("json")) std::printf("%s\n", all.dump(2).c_str());
  return 0;
}

const omniloc::cli::Command kModels{
    {"models", "list the backbone architectures (family, in-paper mark, descriptor size, parameters)",
     "usage: omniloc models [--classes N] [--json]\n"
     "  Lists every architecture omniloc builds, with torchvision's name. `paper` marks the six of\n"
     "  Cabrera et al.; descriptor is the size of the global-average-pool descriptor; params counts every\n"
     "  parameter (no buffers) of the network built with N classes (default 9).",
     run_models}};

}  // namespace
