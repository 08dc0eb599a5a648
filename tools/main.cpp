// omniloc: hierarchical visual localization on a from-scratch CNN engine. `omniloc --help` lists the commands.
#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include "tools/cli.h"

namespace {
void print_overview() {
  std::printf(
      "omniloc: CNN-based hierarchical localization of a mobile robot from omnidirectional images\n\n"
      "usage: omniloc COMMAND [options]     (omniloc COMMAND --help for a command's options)\n\ncommands:\n");
  for (const auto& [name, spec] : omniloc::cli::commands()) std::printf("  %-12s %s\n", name.c_str(), spec.summary.c_str());
}
}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty() || args[0] == "--help" || args[0] == "-h" || args[0] == "help") {
    print_overview();
    return args.empty() ? 2 : 0;
  }
  const auto& cmds = omniloc::cli::commands();
  auto it = cmds.find(args[0]);
  if (it == cmds.end()) {
    std::fprintf(stderr, "omniloc: unknown command '%s' (omniloc --help lists them)\n", args[0].c_str());
    return 2;
  }
  const auto& spec = it->second;
  std::vector<std::string> rest(args.begin() + 1, args.end());
  for (const auto& a : rest) {
    if (a == "--help" || a == "-h") {
      std::printf("%s\n", spec.usage.c_str());
      return 0;
    }
  }
  try {
    return spec.run(rest);
  } catch (const omniloc::cli::UsageError& e) {
    std::fprintf(stderr, "omniloc %s: %s\n\n%s\n", spec.name.c_str(), e.what(), spec.usage.c_str());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "omniloc %s: error: %s\n", spec.name.c_str(), e.what());
    return 1;
  }
}
