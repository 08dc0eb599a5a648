// `omniloc version`: the build and the kernels this CPU runs.
#include <cstdio>

#include "engine/kernels/cpu_features.h"
#include "engine/threading.h"
#include "tools/cli.h"

namespace {
int run_version(const std::vector<std::string>& args) {
  omniloc::cli::ArgParser parsed(args, {}, {});
  if (!parsed.positionals().empty()) throw omniloc::cli::UsageError("takes no arguments");
  const auto& f = omniloc::kernels::cpu_features();
  std::printf("omniloc 0.1.0\nkernels: %s (best this CPU runs: %s)\nthreads: %d\n",
              omniloc::kernels::isa_name(omniloc::kernels::active_isa()),
              omniloc::kernels::isa_name(omniloc::kernels::best_supported_isa()), omniloc::num_threads());
  std::printf("cpu: avx2 %d fma %d avx512f %d avx512bw %d avx512_bf16 %d avx512_vnni %d\n", f.avx2, f.fma, f.avx512f,
              f.avx512bw, f.avx512_bf16, f.avx512_vnni);
  return 0;
}
const omniloc::cli::Command kVersion{{"version", "print the version, the SIMD kernels in use and the thread count",
                                      "usage: omniloc version", run_version}};
}  // namespace
