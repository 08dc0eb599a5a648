// `omniloc bench gemm`: times the SGEMM kernel on one shape. Warm-up, then samples (each a batch of calls long
// enough to time reliably) until about a second has passed (at least 3 samples), reporting the median.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm.h"
#include "engine/random.h"
#include "engine/threading.h"
#include "tools/bench_modes.h"
#include "tools/cli.h"

namespace omniloc::cli {

const char* const kBenchGemmUsage =
    "usage: omniloc bench gemm --m M --n N --k K [--threads T] [--isa scalar|avx2|avx512] [--trans-a] [--trans-b]\n"
    "                          [--json]\n"
    "  times C[M,N] = A[M,K] * B[K,N] (row-major, random floats) and prints the median GFLOP/s;\n"
    "  --json prints one JSON object on the last line: gflops, median_ms, m, n, k, threads, isa.";

namespace {
double seconds_now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

int64_t positive_dim(const ArgParser& args, const char* name) {
  const int64_t v = args.get_int64(name, 0);
  if (!args.has(name)) throw UsageError(std::string("missing required option --") + name);
  if (v < 1 || v > 65536) throw UsageError(std::string("--") + name + " must be between 1 and 65536");
  return v;
}
}  // namespace

int run_bench_gemm(const std::vector<std::string>& raw) {
  ArgParser args(raw, {"m", "n", "k", "threads", "isa"}, {"json", "trans-a", "trans-b"});
  if (!args.positionals().empty()) throw UsageError("unexpected argument '" + args.positionals()[0] + "'");
  const int64_t m = positive_dim(args, "m"), n = positive_dim(args, "n"), k = positive_dim(args, "k");
  if (static_cast<double>(m) * k + static_cast<double>(k) * n + static_cast<double>(m) * n > 1.5e9)
    throw UsageError("operands too large (more than 6 GB of floats)");
  apply_threads(args);
  kernels::Isa isa = kernels::active_isa();
  if (auto name = args.optional("isa")) {
    auto parsed = kernels::parse_isa(*name);
    if (!parsed) throw UsageError("--isa: unknown value '" + *name + "' (expected scalar, avx2 or avx512)");
    if (*parsed > kernels::best_supported_isa())
      throw UsageError("--isa " + *name + ": this CPU cannot run it (best: " +
                       kernels::isa_name(kernels::best_supported_isa()) + ")");
    isa = *parsed;
  }
  kernels::ScopedIsa scoped_isa(isa);
  const bool ta = args.flag("trans-a"), tb = args.flag("trans-b");
  const kernels::GemmShape shape{m, n, k, ta, tb, ta ? m : k, tb ? k : n, n};

  Rng rng(1);
  std::vector<float> a(static_cast<size_t>(m * k)), b(static_cast<size_t>(k * n)), c(static_cast<size_t>(m * n));
  for (float& v : a) v = rng.uniform(-1.0f, 1.0f);
  for (float& v : b) v = rng.uniform(-1.0f, 1.0f);
  auto call = [&] { kernels::sgemm(shape, 1.0f, a.data(), b.data(), 0.0f, c.data()); };

  double t0 = seconds_now();
  call();  // warm-up: page faults, packing buffers, OpenMP thread start
  const double first = seconds_now() - t0;
  const int per_sample = static_cast<int>(std::clamp(2e-3 / std::max(first, 1e-9), 1.0, 1e6));
  std::vector<double> sample_ms;
  const double start = seconds_now();
  while (sample_ms.size() < 3 || (seconds_now() - start < 1.0 && sample_ms.size() < 10000)) {
    t0 = seconds_now();
    for (int r = 0; r < per_sample; ++r) call();
    sample_ms.push_back((seconds_now() - t0) * 1e3 / per_sample);
  }
  std::sort(sample_ms.begin(), sample_ms.end());
  const double median_ms = sample_ms[sample_ms.size() / 2];
  const double gflops = 2.0 * m * n * k / (median_ms * 1e-3) / 1e9;

  std::printf("sgemm %lldx%lldx%lld%s%s  isa %s  threads %d: median %.4f ms, %.1f GFLOP/s (%zu samples of %d)\n",
              static_cast<long long>(m), static_cast<long long>(n), static_cast<long long>(k), ta ? " At" : "",
              tb ? " Bt" : "", kernels::isa_name(isa), num_threads(), median_ms, gflops, sample_ms.size(), per_sample);
  if (args.flag("json")) {
    nlohmann::json j = {{"gflops", gflops}, {"median_ms", median_ms}, {"m", m},
                        {"n", n},           {"k", k},                 {"threads", num_threads()},
                        {"isa", kernels::isa_name(isa)}, {"trans_a", ta}, {"trans_b", tb},
                        {"samples", sample_ms.size()}};
    std::printf("%s\n", j.dump().c_str());
  }
  return 0;
}

}  // namespace omniloc::cli
