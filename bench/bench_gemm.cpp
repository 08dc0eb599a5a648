// SGEMM throughput, omniloc against Eigen in the same run: square sizes 256..2048 on 1 and 2 threads, and the
// real GEMM shapes of the backbones' 1x1 convolutions at a 128x512 input (8x32 pixels at stride 16/32).
// Each benchmark reports GFLOP/s (2*M*N*K per iteration over wall time) as the counter "GFLOP/s".
//   build-<you>/bin/bench_gemm --benchmark_filter='Square/.*/1024/'
#include <benchmark/benchmark.h>

#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm.h"
#include "engine/random.h"
#include "engine/threading.h"

#ifdef OMNILOC_HAVE_EIGEN
#include <Eigen/Core>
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
using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
void eigen_sgemm(benchmark::State& state) {
  const int64_t m = state.range(0), n = state.range(1), k = state.range(2);
  Eigen::setNbThreads(static_cast<int>(state.range(3)));
  Operands o(m, n, k);
  Eigen::Map<const RowMajor> a(o.a.data(), m, k), b(o.b.data(), k, n);
  Eigen::Map<RowMajor> c(o.c.data(), m, n);
  for (auto _ : state) {
    c.noalias() = a * b;
    benchmark::DoNotOptimize(o.c.data());
    benchmark::ClobberMemory();
  }
  set_rate(state, m, n, k);
}
#endif

struct Shape {
  const char* name;
  int64_t m, n, k;
};
// The backbones' 1x1-conv GEMMs at 128x512 input: M = Cout, N = pixels, K = Cin.
const Shape kLayerShapes[] = {
    {"resnet152_layer3_1x1_expand", 1024, 256, 256}, {"resnet152_layer3_1x1_reduce", 256, 256, 1024},
    {"convnext_large_mlp_fc1", 3072, 256, 768},      {"convnext_large_mlp_fc2", 768, 256, 3072},
    {"mobilenetv3_last_expand", 960, 64, 160},
};

void register_all() {
  const int kIsas[] = {int(Isa::Scalar), int(Isa::Avx2), int(Isa::Avx512)};
  for (int64_t size : {256, 512, 1024, 2048})
    for (int threads : {1, 2}) {
      benchmark::RegisterBenchmark("Square/omniloc", omniloc_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({size, size, size, threads, int(omniloc::kernels::best_supported_isa())});
#ifdef OMNILOC_HAVE_EIGEN
      benchmark::RegisterBenchmark("Square/eigen", eigen_sgemm)->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({size, size, size, threads, 0});
#endif
    }
  // Each ISA's kernel on one mid size, one thread.
  for (int isa : kIsas)
    if (isa <= int(omniloc::kernels::best_supported_isa()))
      benchmark::RegisterBenchmark((std::string("Isa/") + omniloc::kernels::isa_name(Isa(isa))).c_str(),
                                   omniloc_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({512, 512, 512, 1, isa});
  for (const Shape& s : kLayerShapes)
    for (int threads : {1, 2}) {
      benchmark::RegisterBenchmark((std::string("Layer/omniloc/") + s.name).c_str(), omniloc_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({s.m, s.n, s.k, threads, int(omniloc::kernels::best_supported_isa())});
      benchmark::RegisterBenchmark((std::string("Layer/omniloc_packed_a/") + s.name).c_str(), omniloc_sgemm_packed_a)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({s.m, s.n, s.k, threads, 0});
#ifdef OMNILOC_HAVE_EIGEN
      benchmark::RegisterBenchmark((std::string("Layer/eigen/") + s.name).c_str(), eigen_sgemm)
          ->UseRealTime()->Unit(benchmark::kMicrosecond)->Args({s.m, s.n, s.k, threads, 0});
#endif
    }
}

}  // namespace

int main(int argc, char** argv) {
  register_all();
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
