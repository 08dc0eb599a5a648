// Replaced by the backbones work (issue 3): this file only keeps the CLI linking until then.
#include <stdexcept>

#include "tools/bench_modes.h"

namespace omniloc::cli {
const char* const kBenchModelUsage =
    "usage: omniloc bench --arch A [--height 128 --width 512 --batch 1 --threads T] [--json]";
int run_bench_model(const std::vector<std::string>&) { throw std::runtime_error("bench --arch is not built yet"); }
}  // namespace omniloc::cli
