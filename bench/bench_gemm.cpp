// SGEMM throughput, omniloc against Eigen and (when libopenblas-dev is installed) OpenBLAS in the same run:
// square sizes 256..2048 on 1 and 2 threads, and the real GEMM shapes of the backbones' 1x1 convolutions at a
// 128x512 input (8x32 pixels at stride 16/32).
// Each benchmark reports GFLOP/s (2*M*N*K per iteration over wall time) as the counter "GFLOP/s".
// Eigen runs the variant compiled for the best ISA this CPU has (bench/eigen_sgemm_ref.h: AVX-512, AVX2+FMA or
// the SSE2 baseline; the Isa/eigen_* rows time each one), so the ratio is against Eigen's best here, not
// against an SSE2 build. On the console tables of omniloc / Eigen and omniloc / OpenBLAS ratios follow the rows.
// This host's speed drifts by 10-30 % over seconds (other tenants), so compare with repetitions interleaved:
//   build/bin/bench_gemm --benchmark_filter='Square/.*/(1024|2048)/' --benchmark_repetitions=5
//                        --benchmark_enable_random_interleaving=true   (one command line)
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstring>
#include <map>
#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemm_avx512_choice.h"
#include "engine/random.h"
#include "engine/threading.h"

#ifdef OMNILOC_HAVE_EIGEN
#include "bench/eigen_sgemm_ref.h"
#endif
#ifdef OMNILOC_HAVE_OPENBLAS
#include <cblas.h>
#include <unistd.h>

#include <cstdlib>
#endif

namespace {

using omniloc::kernels::Isa;

struct Operands {
  std::vector<float> a, b, c;
  Operands(int64_t m, int64_t n, int64_t k)
      : a(static_cast<size_t>(m * k)), b(static_cast<size_t>(k * n)), c(static_cast<size_t>(m * n)) {
    omniloc::Rng rng(7);
    for (float& v : a) v = rng.uniform(-1.0f, 1.0f);
    for (float& v : b) v = rng.uniform(-1.0f, 1.0f);
  }
};

void set_rate(benchmark::State& state, int64_t m, int64_t n, int64_t k) {
  state.counters["GFLOP/s"] =
      benchmark::Counter(2e-9 * double(m) * double(n) * double(k), benchmark::Counter::kIsIterationInvariantRate);
}

// args: m, n, k, threads, isa
void omniloc_sgemm(benchmark::State& state) {
  const int64_t m = state.range(0), n = state.range(1), k = state.range(2);
  const auto isa = static_cast<Isa>(state.range(4));
  if (isa > omniloc::kernels::best_supported_isa()) {
    state.SkipWithError("this CPU cannot run that ISA");
    return;
  }
  omniloc::ScopedNumThreads threads(static_cast<int>(state.range(3)));
  omniloc::kernels::ScopedIsa scoped(isa);
  Operands o(m, n, k);
  for (auto _ : state) {
    omniloc::kernels::sgemm(m, n, k, o.a.data(), o.b.data(), o.c.data());
    benchmark::DoNotOptimize(o.c.data());
    benchmark::ClobberMemory();
  }
  set_rate(state, m, n, k);
}

// args: m, n, k, threads; the AVX-512 micro-kernel variant (gemm_avx512_choice.h) is bound at registration,
// so a variant's row and its intrinsics twin differ only in the name's variant part.
using omniloc::kernels::gemm_detail::Avx512SgemmKernel;
void omniloc_sgemm_variant(benchmark::State& state, Avx512SgemmKernel variant) {
  const int64_t m = state.range(0), n = state.range(1), k = state.range(2);
  if (omniloc::kernels::best_supported_isa() != Isa::Avx512) {
    state.SkipWithError("this CPU cannot run AVX-512");
    return;
  }
  omniloc::ScopedNumThreads threads(static_cast<int>(state.range(3)));
  omniloc::kernels::ScopedIsa scoped(Isa::Avx512);
  const Avx512SgemmKernel previous = omniloc::kernels::gemm_detail::avx512_sgemm_kernel();
  omniloc::kernels::gemm_detail::set_avx512_sgemm_kernel(variant);
  Operands o(m, n, k);
  for (auto _ : state) {
    omniloc::kernels::sgemm(m, n, k, o.a.data(), o.b.data(), o.c.data());
    benchmark::DoNotOptimize(o.c.data());
    benchmark::ClobberMemory();
  }
  omniloc::kernels::gemm_detail::set_avx512_sgemm_kernel(previous);
  set_rate(state, m, n, k);
}

// The same, with A pre-packed once (how the conv layers use their weights).
void omniloc_sgemm_packed_a(benchmark::State& state) {
  const int64_t m = state.range(0), n = state.range(1), k = state.range(2);
  omniloc::ScopedNumThreads threads(static_cast<int>(state.range(3)));
  Operands o(m, n, k);
  const auto packed = omniloc::kernels::pack_a({.m = m, .k = k, .lda = k}, o.a.data());
  for (auto _ : state) {
    omniloc::kernels::sgemm_packed_a(packed, {.n = n, .ldb = n, .ldc = n}, 1.0f, o.b.data(), 0.0f, o.c.data());
    benchmark::DoNotOptimize(o.c.data());
    benchmark::ClobberMemory();
  }
  set_rate(state, m, n, k);
}

#ifdef OMNILOC_HAVE_EIGEN
// args: m, n, k, threads, isa of the Eigen build to run
void eigen_sgemm(benchmark::State& state) {
  const int64_t m = state.range(0), n = state.range(1), k = state.range(2);
  const auto isa = static_cast<Isa>(state.range(4));
  if (isa > omniloc::kernels::best_supported_isa()) {
    state.SkipWithError("this CPU cannot run that ISA");
    return;
  }
  Operands o(m, n, k);
  const omniloc::bench::EigenSgemmArgs args{.m = m, .n = n, .k = k, .a = o.a.data(), .b = o.b.data(),
                                            .c = o.c.data(), .threads = static_cast<int>(state.range(3))};
  for (auto _ : state) {
    omniloc::bench::eigen_sgemm(isa, args);
    benchmark::DoNotOptimize(o.c.data());
    benchmark::ClobberMemory();
  }
  set_rate(state, m, n, k);
}
#endif

#ifdef OMNILOC_HAVE_OPENBLAS
// args: m, n, k, threads, (isa: unused, OpenBLAS picks its own kernel for the CPU)
void openblas_sgemm(benchmark::State& state) {
  const int64_t m = state.range(0), n = state.range(1), k = state.range(2);
  openblas_set_num_threads(static_cast<int>(state.range(3)));
  Operands o(m, n, k);
  for (auto _ : state) {
    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, static_cast<int>(m), static_cast<int>(n),
                static_cast<int>(k), 1.0f, o.a.data(), static_cast<int>(k), o.b.data(), static_cast<int>(n), 0.0f,
                o.c.data(), static_cast<int>(n));
    benchmark::DoNotOptimize(o.c.data());
    benchmark::ClobberMemory();
  }
  set_rate(state, m, n, k);
}

// OpenBLAS reads its settings from the environment when the library loads, so they are fixed here by running
// this program again with them changed, once: its idle workers then sleep at once instead of spinning for
// 2^28 cycles (~75 ms) into the next benchmark, and it runs its best kernel for this CPU (this machine's
// environment sets OPENBLAS_CORETYPE=Haswell and OPENBLAS_L2_SIZE=512, which halve its AVX-512 speed).
// OMNILOC_BENCH_KEEP_OPENBLAS_ENV=1 keeps the environment as it is.
void reexec_with_openblas_settings(char** argv) {
  if (std::getenv("OMNILOC_BENCH_OPENBLAS_ENV_SET") || std::getenv("OMNILOC_BENCH_KEEP_OPENBLAS_ENV")) return;
  setenv("OMNILOC_BENCH_OPENBLAS_ENV_SET", "1", 1);
  setenv("OPENBLAS_THREAD_TIMEOUT", "4", 0);
  for (const char* name : {"OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"})
    if (const char* v = std::getenv(name)) {
      std::fprintf(stderr, "bench_gemm: unsetting %s=%s for OpenBLAS's own choice of kernel\n", name, v);
      unsetenv(name);
    }
  execv("/proc/self/exe", argv);
  std::perror("bench_gemm: re-running with OpenBLAS settings failed; going on as started");
}
#endif

// The console table, then "omniloc / Eigen" for every omniloc row whose Eigen twin (the same name with
// "eigen" for the omniloc variant) ran: the ratio of wall-clock GFLOP/s, and the ratio of CPU time per call
// (Eigen's over omniloc's), which is the A/B figure on a loaded machine for one thread (with two, it also
// counts the OpenMP threads' waiting). A row's median aggregate when --benchmark_repetitions asks for them,
// else its single run.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  RatioReporter() : ConsoleReporter(OO_Tabular) {}
  void ReportRuns(const std::vector<Run>& runs) override {
    ConsoleReporter::ReportRuns(runs);
    for (const Run& run : runs) {
      const auto it = run.counters.find("GFLOP/s");
      if (run.error_occurred || it == run.counters.end()) continue;
      const bool median = run.run_type == Run::RT_Aggregate && run.aggregate_name == "median";
      if (run.run_type == Run::RT_Aggregate && !median) continue;
      const std::string name = run.run_name.str();
      if (median || !medians_.count(name)) {
        if (!gflops_.count(name)) order_.push_back(name);
        gflops_[name] = it->second.value;
        cpu_time_[name] = run.GetAdjustedCPUTime();
        if (median) medians_[name] = true;
      }
    }
  }
  void Finalize() override {
    print_kernel_ratios();
    char eigen_title[160];
    std::snprintf(eigen_title, sizeof eigen_title, "omniloc / Eigen (Eigen built for %s)",
                  omniloc::kernels::isa_name(omniloc::kernels::best_supported_isa()));
    print_reference_ratios("eigen", eigen_title);
#ifdef OMNILOC_HAVE_OPENBLAS
    char openblas_title[320];
    std::snprintf(openblas_title, sizeof openblas_title, "omniloc / OpenBLAS (%s, core %s)", openblas_get_config(),
                  openblas_get_corename());
    print_reference_ratios("openblas", openblas_title);
#endif
    ConsoleReporter::Finalize();
  }

 private:
  // Every omniloc row whose twin (the same name with `reference` for the omniloc variant) ran.
  void print_reference_ratios(const std::string& reference, const char* title) {
    bool header = false;
    for (const std::string& name : order_) {
      for (const char* variant : {"/omniloc/", "/omniloc_packed_a/"}) {
        const auto at = name.find(variant);
        if (at == std::string::npos) continue;
        const std::string twin = name.substr(0, at) + "/" + reference + "/" + name.substr(at + std::strlen(variant));
        const auto ref = gflops_.find(twin);
        if (ref == gflops_.end() || ref->second <= 0) continue;
        if (!header) {
          std::printf("\n%s: wall GFLOP/s ratio, CPU-time ratio\n", title);
          header = true;
        }
        const double cpu = cpu_time_[name] > 0 ? cpu_time_[twin] / cpu_time_[name] : 0.0;
        std::printf("  %-62s %7.1f / %7.1f GFLOP/s = %5.2fx   cpu %5.2fx\n", name.c_str(), gflops_[name],
                    ref->second, gflops_[name] / ref->second, cpu);
      }
    }
  }

  // "Kernel/<variant>/<shape>" rows against "Kernel/intrinsics/<shape>": CPU time per call, intrinsics over
  // the variant (> 1: the variant is faster).
  void print_kernel_ratios() {
    bool header = false;
    for (const std::string& name : order_) {
      if (name.rfind("Kernel/", 0) != 0 || name.rfind("Kernel/intrinsics/", 0) == 0) continue;
      const auto slash = name.find('/', 7);
      if (slash == std::string::npos) continue;
      const std::string twin = "Kernel/intrinsics" + name.substr(slash);
      if (!cpu_time_.count(twin) || cpu_time_[name] <= 0) continue;
      if (!header) {
        std::printf("\nAVX-512 micro-kernel variant / intrinsics kernel: wall GFLOP/s ratio, CPU-time ratio\n");
        header = true;
      }
      std::printf("  %-62s %7.1f / %7.1f GFLOP/s = %5.2fx   cpu %5.2fx\n", name.c_str(), gflops_[name],
                  gflops_[twin], gflops_[name] / gflops_[twin], cpu_time_[twin] / cpu_time_[name]);
    }
  }

  std::vector<std::string> order_;
  std::map<std::string, double> gflops_, cpu_time_;
  std::map<std::string, bool> medians_;
};

struct Shape {
  const char* name;
  int64_t m, n, k;
};
// The backbones' 1x1-conv GEMMs at 128x512 input: M = Cout, N = pixels, K = Cin.
const Shape kLayerShapes[] = {
    {"resnet152_layer3_1x1_expand", 1024, 256, 256}, {"resnet152_layer3_1x1_reduce", 256, 256, 1024},
    {"convnext_large_mlp_fc1", 3072, 256, 768},      {"convnext_large_mlp_fc2", 768, 256, 3072},
    {"mobilenetv3_last_expand", 960, 64, 160},
    // Narrowing layers on big maps: a small M against thousands of columns.
    {"convnext_large_stage1_fc2", 192, 4096, 768},   {"resnet152_layer1_1x1_reduce", 64, 4096, 256},
    {"convnext_large_stage1_fc1", 768, 4096, 192},
};

void register_all() {
  const int kIsas[] = {int(Isa::Scalar), int(Isa::Avx2), int(Isa::Avx512)};
  // The last argument is the ISA of omniloc's kernel or of Eigen's build; both use the best this CPU has
  // (so a row and its Eigen twin have the same arguments; omniloc_packed_a ignores it: it runs the active ISA,
  // the best by default).
  const int best = int(omniloc::kernels::best_supported_isa());
  for (int64_t size : {256, 512, 1024, 2048})
    for (int threads : {1, 2}) {
      benchmark::RegisterBenchmark("Square/omniloc", omniloc_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({size, size, size, threads, best});
#ifdef OMNILOC_HAVE_EIGEN
      benchmark::RegisterBenchmark("Square/eigen", eigen_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({size, size, size, threads, best});
#endif
#ifdef OMNILOC_HAVE_OPENBLAS
      benchmark::RegisterBenchmark("Square/openblas", openblas_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({size, size, size, threads, best});
#endif
    }
  // Each ISA's kernel (and each Eigen build) on one mid size, one thread.
  for (int isa : kIsas)
    if (isa <= best) {
      benchmark::RegisterBenchmark((std::string("Isa/") + omniloc::kernels::isa_name(Isa(isa))).c_str(),
                                   omniloc_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({512, 512, 512, 1, isa});
#ifdef OMNILOC_HAVE_EIGEN
      // In place of "scalar", Eigen's baseline build: SSE2, which every x86-64 has.
      const std::string eigen_isa = isa == int(Isa::Scalar) ? "sse2" : omniloc::kernels::isa_name(Isa(isa));
      benchmark::RegisterBenchmark(("Isa/eigen_" + eigen_isa).c_str(), eigen_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({512, 512, 512, 1, isa});
#endif
    }
  for (const Shape& s : kLayerShapes)
    for (int threads : {1, 2}) {
      benchmark::RegisterBenchmark((std::string("Layer/omniloc/") + s.name).c_str(), omniloc_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({s.m, s.n, s.k, threads, best});
      benchmark::RegisterBenchmark((std::string("Layer/omniloc_packed_a/") + s.name).c_str(), omniloc_sgemm_packed_a)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({s.m, s.n, s.k, threads, best});
#ifdef OMNILOC_HAVE_EIGEN
      benchmark::RegisterBenchmark((std::string("Layer/eigen/") + s.name).c_str(), eigen_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({s.m, s.n, s.k, threads, best});
#endif
#ifdef OMNILOC_HAVE_OPENBLAS
      benchmark::RegisterBenchmark((std::string("Layer/openblas/") + s.name).c_str(), openblas_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({s.m, s.n, s.k, threads, best});
#endif
    }
}

// The asm / asm-embedded / intrinsics AVX-512 kernels on the 1024^3 and 2048^3 squares and the layer shapes,
// one thread, registered side by side (run with --benchmark_enable_random_interleaving=true for an A/B).
void register_kernel_variants() {
  std::vector<Shape> shapes = {{"square_1024", 1024, 1024, 1024}, {"square_2048", 2048, 2048, 2048}};
  for (const Shape& s : kLayerShapes) shapes.push_back(s);
  for (const Shape& s : shapes)
    for (Avx512SgemmKernel v : {Avx512SgemmKernel::Asm, Avx512SgemmKernel::AsmEmbedded, Avx512SgemmKernel::Intrinsics}) {
      const std::string name =
          std::string("Kernel/") + omniloc::kernels::gemm_detail::avx512_sgemm_kernel_name(v) + "/" + s.name;
      benchmark::RegisterBenchmark(name.c_str(), omniloc_sgemm_variant, v)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({s.m, s.n, s.k, 1});
    }
}

// --benchmark_format=json/csv keeps Google Benchmark's own reporter (machine-readable output, no ratio table).
bool console_output(int argc, char** argv) {
  for (int i = 1; i < argc; ++i)
    if (std::strncmp(argv[i], "--benchmark_format=", 19) == 0 && std::strcmp(argv[i] + 19, "console") != 0)
      return false;
  return true;
}

}  // namespace

int main(int argc, char** argv) {
#ifdef OMNILOC_HAVE_OPENBLAS
  reexec_with_openblas_settings(argv);
#endif
  register_all();
  register_kernel_variants();
  const bool console = console_output(argc, argv);
  benchmark::Initialize(&argc, argv);
  if (console) {
    RatioReporter reporter;
    benchmark::RunSpecifiedBenchmarks(&reporter);
  } else {
    benchmark::RunSpecifiedBenchmarks();
  }
  benchmark::Shutdown();
  return 0;
}
