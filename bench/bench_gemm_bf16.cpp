// BF16 against FP32 GEMM with a pre-packed A (the inference path: weights packed once), same run, same
// shapes: square 1024 and 2048, and the real GEMM shapes of the backbones' convolutions at a 128x512 input
// (M = output channels, N = output pixels, K = input channels x kernel area). Reports "GFLOP/s" (2*M*N*K per
// iteration); the ratio of a bf16 row to its fp32 twin is the figure docs/gemm.md quotes. Set
// OMNILOC_BENCH_CLOCK=cpu to time with the process CPU clock when the machine is shared.
//   build/bin/bench_gemm_bf16 --benchmark_filter='Packed/.*/1024/'
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <cstring>
#include <vector>

#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/linear_bf16.h"
#include "engine/random.h"
#include "engine/threading.h"

namespace {

using omniloc::kernels::Precision;

// args: m, n, k, threads, precision (0 fp32, 1 bf16)
void packed_gemm(benchmark::State& state) {
  const int64_t m = state.range(0), n = state.range(1), k = state.range(2);
  const auto precision = state.range(4) ? Precision::Bf16 : Precision::Fp32;
  if (precision == Precision::Bf16 && !omniloc::kernels::bf16_hardware()) {
    state.SkipWithError("this CPU has no AVX512_BF16");
    return;
  }
  omniloc::ScopedNumThreads threads(static_cast<int>(state.range(3)));
  std::vector<float> a(static_cast<size_t>(m * k)), b(static_cast<size_t>(k * n)), c(static_cast<size_t>(m * n));
  omniloc::Rng rng(7);
  for (float& v : a) v = rng.uniform(-1.0f, 1.0f);
  for (float& v : b) v = rng.uniform(-1.0f, 1.0f);
  const omniloc::kernels::PackedA packed = omniloc::kernels::pack_a({m, k, false, k}, a.data(), precision);
  for (auto _ : state) {
    omniloc::kernels::sgemm_packed_a(packed, {n, false, n, n}, 1.0f, b.data(), 0.0f, c.data());
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
  }
  state.counters["GFLOP/s"] =
      benchmark::Counter(2e-9 * double(m) * double(n) * double(k), benchmark::Counter::kIsIterationInvariantRate);
}

// A linear layer at a small batch, FP32 (sgemm's GEMV path for batch 1) against BF16 weights; "GB/s" is the
// weight bytes read per second. args: out, in, batch, threads, precision
void linear(benchmark::State& state) {
  const int64_t out = state.range(0), in = state.range(1), batch = state.range(2);
  const bool bf16 = state.range(4) != 0;
  omniloc::ScopedNumThreads threads(static_cast<int>(state.range(3)));
  std::vector<float> w(static_cast<size_t>(out * in)), x(static_cast<size_t>(batch * in)), y(static_cast<size_t>(batch * out));
  omniloc::Rng rng(7);
  for (float& v : w) v = rng.uniform(-1.0f, 1.0f);
  for (float& v : x) v = rng.uniform(-1.0f, 1.0f);
  const omniloc::kernels::LinearWeightsBf16 packed = bf16 ? omniloc::kernels::LinearWeightsBf16(w.data(), out, in)
                                                          : omniloc::kernels::LinearWeightsBf16();
  for (auto _ : state) {
    if (bf16) omniloc::kernels::linear_forward_bf16(packed, x.data(), batch, nullptr, y.data());
    else omniloc::kernels::sgemm({batch, out, in, false, true, in, in, out}, 1.0f, x.data(), w.data(), 0.0f, y.data());
    benchmark::DoNotOptimize(y.data());
    benchmark::ClobberMemory();
  }
  state.counters["GB/s"] = benchmark::Counter(1e-9 * double(out * in) * (bf16 ? 2 : 4),
                                              benchmark::Counter::kIsIterationInvariantRate);
}

void add_linear(const char* name, int64_t out, int64_t in, int64_t batch) {
  for (int threads : {1, 2})
    for (int precision : {0, 1})
      benchmark::RegisterBenchmark((std::string("Linear/") + name + (precision ? "/bf16" : "/fp32")).c_str(), linear)
          ->Args({out, in, batch, threads, precision})
          ->ArgNames({"out", "in", "batch", "threads", "bf16"})
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
}

void add_shape(const char* name, int64_t m, int64_t n, int64_t k) {
  for (int threads : {1, 2})
    for (int precision : {0, 1}) {
      auto* b = benchmark::RegisterBenchmark(
          (std::string("Packed/") + name + (precision ? "/bf16" : "/fp32")).c_str(), packed_gemm);
      b->Args({m, n, k, threads, precision})->ArgNames({"m", "n", "k", "threads", "bf16"});
      const char* clock = std::getenv("OMNILOC_BENCH_CLOCK");
      if (!(clock && std::strcmp(clock, "cpu") == 0)) b->UseRealTime();
      b->Unit(benchmark::kMillisecond);
    }
}

}  // namespace

int main(int argc, char** argv) {
  add_shape("square", 1024, 1024, 1024);
  add_shape("square", 2048, 2048, 2048);
  // ResNet-152 at 3x128x512: layer1 3x3 (64 -> 64 on 32x128), layer3 1x1 (1024 -> 256 on 8x32), layer4 3x3
  // (512 -> 512 on 4x16); ConvNeXt-L stage 3 pointwise (768 -> 3072 on 8x32); EfficientNetV2-L fused 3x3
  // (64 -> 256 on 32x128).
  add_shape("resnet_l1_3x3", 64, 4096, 576);
  add_shape("resnet_l3_1x1", 256, 256, 1024);
  add_shape("resnet_l4_3x3", 512, 64, 4608);
  add_shape("convnext_s3_pw1", 3072, 256, 768);
  add_shape("effv2_fused_3x3", 256, 4096, 576);
  // AlexNet's classifier.1 (9216 -> 4096) per query and when a map is built (batch 16).
  add_linear("alexnet_fc1", 4096, 9216, 1);
  add_linear("alexnet_fc1", 4096, 9216, 16);
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
