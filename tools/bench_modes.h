// `omniloc bench` has two modes, each in its own file: `omniloc bench gemm ...` (tools/cli_bench_gemm.cpp)
// `omniloc bench --arch A ...` (tools/cli_bench_model.cpp) and `omniloc bench localize ...`
// (tools/cli_bench_localize.cpp), `omniloc bench train ...` (tools/cli_bench_train.cpp).
#pragma once

#include <string>
#include <vector>

namespace omniloc::cli {
int run_bench_gemm(const std::vector<std::string>& args);   // args after "gemm"
int run_bench_model(const std::vector<std::string>& args);
int run_bench_localize(const std::vector<std::string>& args);  // args after "localize"
int run_bench_train(const std::vector<std::string>& args);     // args after "train"
extern const char* const kBenchGemmUsage;
extern const char* const kBenchModelUsage;
extern const char* const kBenchLocalizeUsage;
extern const char* const kBenchTrainUsage;
}  // namespace omniloc::cli
