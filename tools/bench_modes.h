// `omniloc bench` has two modes, each in its own file: `omniloc bench gemm ...` (tools/cli_bench_gemm.cpp)
// and `omniloc bench --arch A ...` (tools/cli_bench_model.cpp).
#pragma once

#include <string>
#include <vector>

namespace omniloc::cli {
int run_bench_gemm(const std::vector<std::string>& args);   // args after "gemm"
int run_bench_model(const std::vector<std::string>& args);
extern const char* const kBenchGemmUsage;
extern const char* const kBenchModelUsage;
}  // namespace omniloc::cli
