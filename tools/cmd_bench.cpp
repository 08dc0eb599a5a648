// `omniloc bench`: whole-backbone timing with random weights, `omniloc bench gemm` for the SGEMM kernel,
// `bench localize` for a localization query and `bench train` for a training step.
#include <string>

#include "tools/bench_modes.h"
#include "tools/cli.h"

namespace {
int run_bench(const std::vector<std::string>& args) {
  if (!args.empty() && args[0] == "gemm") return omniloc::cli::run_bench_gemm({args.begin() + 1, args.end()});
  if (!args.empty() && args[0] == "localize")
    return omniloc::cli::run_bench_localize({args.begin() + 1, args.end()});
  if (!args.empty() && args[0] == "train") return omniloc::cli::run_bench_train({args.begin() + 1, args.end()});
  return omniloc::cli::run_bench_model(args);
}
const omniloc::cli::Command kBench{{"bench",
                                    "time a backbone with random weights (inference or a training step), or the SGEMM kernel",
                                    std::string(omniloc::cli::kBenchModelUsage) + "\n\n" +
                                        omniloc::cli::kBenchGemmUsage + "\n\n" +
                                        omniloc::cli::kBenchLocalizeUsage + "\n\n" +
                                        omniloc::cli::kBenchTrainUsage,
                                    run_bench}};
}  // namespace
