// Replaced by the GEMM work (issue 2): this file only keeps the CLI linking until then.
#include <stdexcept>

#include "tools/bench_modes.h"

namespace omniloc::cli {
const char* const kBenchGemmUsage = "usage: omniloc bench gemm --m M --n N --k K [--threads T] [--json]";
int run_bench_gemm(const std::vector<std::string>&) { throw std::runtime_error("bench gemm is not built yet"); }
}  // namespace omniloc::cli
