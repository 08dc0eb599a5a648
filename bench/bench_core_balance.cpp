// Are this machine's cores equally fast? Each thread of a team runs the same convolution on its own buffers
// (serial inside the team), all at once, and the per-thread medians are compared. On a shared host a core
// whose neighbour is busy can be 10-30 % slower on cache-heavy kernels while its FMA peak is unchanged; the
// kernels' BalancedRange (engine/balanced_range.h) is there for that. docs/threading.md has figures.
//
//   OMP_PROC_BIND=true OMP_PLACES=cores build/bin/bench_core_balance [--threads T] [--rounds R]
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/cpu_features.h"

namespace {

using omniloc::kernels::ConvGeometry;

double seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

struct Case {
  const char* name;
  ConvGeometry g;
};

// Returns each thread's median milliseconds for one call of the case's convolution.
std::vector<double> per_thread_ms(const Case& c, int threads, int rounds) {
  std::vector<std::vector<double>> times(threads, std::vector<double>(rounds));
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num();
    const ConvGeometry& g = c.g;
    std::vector<float> w(g.out_channels * g.in_per_group() * g.kernel_area());
    for (size_t i = 0; i < w.size(); ++i) w[i] = static_cast<float>(int(i * 7 % 13) - 6) * 1e-2f;
    const omniloc::kernels::PackedConvWeights packed = omniloc::kernels::pack_conv_weights(g, w.data());
    std::vector<float> x(g.in_channels * g.in_h * g.in_w, 0.1f), y(g.out_channels * g.out_h() * g.out_w()),
        bias(g.out_channels, 0.0f);
    for (int r = -2; r < rounds; ++r) {  // two warm-up rounds
#pragma omp barrier
      const double t0 = seconds();
      omniloc::kernels::conv2d_forward_packed(g, x.data(), packed, w.data(), bias.data(), y.data(),
                                              omniloc::kernels::ConvActivation::Relu);
      if (r >= 0) times[t][r] = (seconds() - t0) * 1e3;
    }
  }
  std::vector<double> medians;
  for (auto& v : times) {
    std::sort(v.begin(), v.end());
    medians.push_back(v[v.size() / 2]);
  }
  return medians;
}

int parse_positive(const char* flag, const char* value) {
  char* end = nullptr;
  const long v = value ? std::strtol(value, &end, 10) : 0;
  if (!value || *end != '\0' || v < 1 || v > 100000) {
    std::fprintf(stderr, "bench_core_balance: %s needs a positive integer, got '%s'\n", flag, value ? value : "");
    std::exit(2);
  }
  return static_cast<int>(v);
}

}  // namespace

int main(int argc, char** argv) {
  int threads = omp_get_max_threads(), rounds = 200;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--threads") threads = parse_positive("--threads", i + 1 < argc ? argv[++i] : nullptr);
    else if (a == "--rounds") rounds = parse_positive("--rounds", i + 1 < argc ? argv[++i] : nullptr);
    else {
      std::fprintf(stderr, "usage: bench_core_balance [--threads T] [--rounds R]\n");
      return a == "--help" || a == "-h" ? 0 : 2;
    }
  }
  if (threads < 2) {
    std::fprintf(stderr, "bench_core_balance: needs at least two threads (got %d)\n", threads);
    return 2;
  }
  const Case cases[] = {
      {"1x1 1024 -> 512 on 8x32 (GEMM)", {.in_channels = 1024, .in_h = 8, .in_w = 32, .out_channels = 512}},
      {"1x1 256 -> 64 on 32x128 (direct)", {.in_channels = 256, .in_h = 32, .in_w = 128, .out_channels = 64}},
      {"3x3 256 -> 128 on 8x32 (Winograd)",
       {.in_channels = 256, .in_h = 8, .in_w = 32, .out_channels = 128, .kernel_h = 3, .kernel_w = 3, .pad_h = 1,
        .pad_w = 1}},
      {"3x3 512, 32 groups on 8x32 (grouped)",
       {.in_channels = 512, .in_h = 8, .in_w = 32, .out_channels = 512, .kernel_h = 3, .kernel_w = 3, .pad_h = 1,
        .pad_w = 1, .groups = 32}},
      {"3x3 depthwise 480 on 8x32",
       {.in_channels = 480, .in_h = 8, .in_w = 32, .out_channels = 480, .kernel_h = 3, .kernel_w = 3, .pad_h = 1,
        .pad_w = 1, .groups = 480}},
  };
  std::printf("%d threads, each running the case on its own buffers at the same time, %d rounds, isa %s\n", threads,
              rounds, omniloc::kernels::isa_name(omniloc::kernels::active_isa()));
  std::printf("%-40s %s  slowest / fastest\n", "case", "median ms per thread");
  for (const Case& c : cases) {
    const std::vector<double> ms = per_thread_ms(c, threads, rounds);
    std::string cells;
    for (double v : ms) cells += std::to_string(v).substr(0, 5) + " ";
    const auto [lo, hi] = std::minmax_element(ms.begin(), ms.end());
    std::printf("%-40s %s %.3f\n", c.name, cells.c_str(), *hi / *lo);
  }
  return 0;
}
