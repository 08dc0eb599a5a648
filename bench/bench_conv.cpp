// Convolution kernels on the real layer shapes of the six backbones at a 3x128x512 input, batch 1.
//
//   build-*/bin/bench_conv [--benchmark_filter=depthwise] [--benchmark_min_time=0.3]
//
// Each layer runs with the algorithm Auto picks ("auto") and, for the shapes that have a direct kernel, with the
// general im2col + GEMM path as the in-run reference ("im2col_gemm"). Counters: GFLOP/s = 2 * MACs / time; for
// depthwise also GB/s (input + output + weights, once each) and roofline_x = time / max(time at the FMA peak of
// 232 GFLOP/s per core, time at 39 GB/s): 1.0 is the roofline, the target is <= 2.
// MobileNetV3-L's inverted residuals' expansion + depthwise pairs run as the fused kernel ("expand_dw/fused",
// conv2d_expand_depthwise.h) and as the two kernels of the unfused inference path ("expand_dw/two_kernels": the
// packed 1x1, then the depthwise), ReLU after both; GFLOP/s = 2 * (both convs' MACs) / time.
// The grouped (ResNeXt) layers also run backward at batch 16 ("N16/grad_input", "N16/grad_weight"), Auto's
// direct kernels beside im2col + GEMM.
// OMNILOC_BENCH_CLOCK=cpu computes the counters from the process CPU time divided by the thread count instead of
// the wall clock: on a machine shared with other jobs the wall clock mostly measures the wait for a core
// (docs/convolution.md's figures use it with OMNILOC_NUM_THREADS=1).
#include <benchmark/benchmark.h>

#include <time.h>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_expand_depthwise.h"
#include "engine/kernels/conv2d_pointwise.h"
#include "engine/kernels/conv2d_winograd.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/cpu_features.h"
#include "engine/random.h"
#include "engine/tensor.h"
#include "engine/threading.h"

namespace {

using omniloc::kernels::ConvAlgorithm;
using omniloc::kernels::ConvGeometry;

struct Layer {
  std::string name;
  ConvGeometry g;
};

ConvGeometry conv(int64_t cin, int64_t h, int64_t w, int64_t cout, int64_t k, int64_t stride, int64_t groups = 1,
                  int64_t pad = -1) {
  ConvGeometry g;
  g.in_channels = cin, g.in_h = h, g.in_w = w, g.out_channels = cout;
  g.kernel_h = g.kernel_w = k;
  g.stride_h = g.stride_w = stride;
  g.pad_h = g.pad_w = pad < 0 ? (k - 1) / 2 : pad;
  g.groups = groups;
  return g;
}
ConvGeometry dw(int64_t c, int64_t h, int64_t w, int64_t k, int64_t stride) { return conv(c, h, w, c, k, stride, c); }

const std::vector<Layer>& layers() {
  static const std::vector<Layer> l = {
      {"alexnet/features.0 11x11s4 3->64", conv(3, 128, 512, 64, 11, 4, 1, 2)},
      {"alexnet/features.3 5x5 64->192", conv(64, 15, 63, 192, 5, 1)},
      {"alexnet/features.6 3x3 192->384", conv(192, 7, 31, 384, 3, 1)},
      {"resnet152/conv1 7x7s2 3->64", conv(3, 128, 512, 64, 7, 2)},
      {"resnet152/layer1.0.conv2 3x3 64", conv(64, 32, 128, 64, 3, 1)},
      {"resnet152/layer2.0.conv2 3x3s2 128", conv(128, 32, 128, 128, 3, 2)},
      {"resnet152/layer2.1.conv2 3x3 128", conv(128, 16, 64, 128, 3, 1)},
      {"resnet152/layer3.1.conv2 3x3 256", conv(256, 8, 32, 256, 3, 1)},
      {"resnet152/layer4.1.conv2 3x3 512", conv(512, 4, 16, 512, 3, 1)},
      {"resnet152/layer1.0.conv3 1x1 64->256", conv(64, 32, 128, 256, 1, 1)},
      {"resnet152/layer3.1.conv1 1x1 1024->256", conv(1024, 8, 32, 256, 1, 1)},
      {"resnet152/layer3.1.conv3 1x1 256->1024", conv(256, 8, 32, 1024, 1, 1)},
      {"resnet152/layer2.0.downsample.0 1x1s2 256->512", conv(256, 32, 128, 512, 1, 2)},
      {"resnext101/layer1.0.conv2 3x3 256 g64", conv(256, 32, 128, 256, 3, 1, 64)},
      {"resnext101/layer2.0.conv2 3x3s2 512 g64", conv(512, 32, 128, 512, 3, 2, 64)},
      {"resnext101/layer2.1.conv2 3x3 512 g64", conv(512, 16, 64, 512, 3, 1, 64)},
      {"resnext101/layer3.0.conv2 3x3s2 1024 g64", conv(1024, 16, 64, 1024, 3, 2, 64)},
      {"resnext101/layer3.1.conv2 3x3 1024 g64", conv(1024, 8, 32, 1024, 3, 1, 64)},
      {"resnext101/layer4.0.conv2 3x3s2 2048 g64", conv(2048, 8, 32, 2048, 3, 2, 64)},
      {"resnext101/layer4.1.conv2 3x3 2048 g64", conv(2048, 4, 16, 2048, 3, 1, 64)},
      {"mobilenet_v3_large/features.0 3x3s2 3->16", conv(3, 128, 512, 16, 3, 2)},
      {"mobilenet_v3_large/features.1 depthwise 3x3 16", dw(16, 64, 256, 3, 1)},
      {"mobilenet_v3_large/features.2 depthwise 3x3s2 64", dw(64, 64, 256, 3, 2)},
      {"mobilenet_v3_large/features.3 depthwise 3x3 72", dw(72, 32, 128, 3, 1)},
      {"mobilenet_v3_large/features.4 depthwise 5x5s2 72", dw(72, 32, 128, 5, 2)},
      {"mobilenet_v3_large/features.5 depthwise 5x5 120", dw(120, 16, 64, 5, 1)},
      {"mobilenet_v3_large/features.11 depthwise 3x3 480", dw(480, 8, 32, 3, 1)},
      {"mobilenet_v3_large/features.7 depthwise 3x3s2 240", dw(240, 16, 64, 3, 2)},
      {"mobilenet_v3_large/features.8 depthwise 3x3 200", dw(200, 8, 32, 3, 1)},
      {"mobilenet_v3_large/features.9 depthwise 3x3 184", dw(184, 8, 32, 3, 1)},
      {"mobilenet_v3_large/features.12 depthwise 3x3 672", dw(672, 8, 32, 3, 1)},
      {"mobilenet_v3_large/features.13 depthwise 5x5s2 672", dw(672, 8, 32, 5, 2)},
      {"mobilenet_v3_large/features.14 depthwise 5x5 960", dw(960, 4, 16, 5, 1)},
      {"mobilenet_v3_large/features.1 1x1 16->16", conv(16, 64, 256, 16, 1, 1)},
      {"mobilenet_v3_large/features.2 1x1 16->64", conv(16, 64, 256, 64, 1, 1)},
      {"mobilenet_v3_large/features.2 1x1 64->24", conv(64, 32, 128, 24, 1, 1)},
      {"mobilenet_v3_large/features.3 1x1 24->72", conv(24, 32, 128, 72, 1, 1)},
      {"mobilenet_v3_large/features.3 1x1 72->24", conv(72, 32, 128, 24, 1, 1)},
      {"mobilenet_v3_large/features.4 1x1 72->40", conv(72, 16, 64, 40, 1, 1)},
      {"mobilenet_v3_large/features.5 1x1 40->120", conv(40, 16, 64, 120, 1, 1)},
      {"mobilenet_v3_large/features.5 1x1 120->40", conv(120, 16, 64, 40, 1, 1)},
      {"mobilenet_v3_large/features.7 1x1 40->240", conv(40, 16, 64, 240, 1, 1)},
      {"mobilenet_v3_large/features.7 1x1 240->80", conv(240, 8, 32, 80, 1, 1)},
      {"mobilenet_v3_large/features.8 1x1 80->200", conv(80, 8, 32, 200, 1, 1)},
      {"mobilenet_v3_large/features.11 1x1 112->672", conv(112, 8, 32, 672, 1, 1)},
      {"mobilenet_v3_large/features.14 1x1 160->960", conv(160, 4, 16, 960, 1, 1)},
      {"mobilenet_v3_large/features.16 1x1 160->960", conv(160, 4, 16, 960, 1, 1)},
      {"efficientnet_v2_l/features.0 3x3s2 3->32", conv(3, 128, 512, 32, 3, 2)},
      {"efficientnet_v2_l/features.1.0 3x3 32", conv(32, 64, 256, 32, 3, 1)},
      {"efficientnet_v2_l/features.2.1 3x3 64->256", conv(64, 32, 128, 256, 3, 1)},
      {"efficientnet_v2_l/features.3.1 3x3 96->384", conv(96, 16, 64, 384, 3, 1)},
      {"efficientnet_v2_l/features.4.0 depthwise 3x3s2 384", dw(384, 16, 64, 3, 2)},
      {"efficientnet_v2_l/features.4.1 depthwise 3x3 768", dw(768, 8, 32, 3, 1)},
      {"efficientnet_v2_l/features.5.0 depthwise 3x3 1152", dw(1152, 8, 32, 3, 1)},
      {"efficientnet_v2_l/features.5.1 depthwise 3x3 1344", dw(1344, 8, 32, 3, 1)},
      {"efficientnet_v2_l/features.6.0 depthwise 3x3s2 1344", dw(1344, 8, 32, 3, 2)},
      {"efficientnet_v2_l/features.6.1 depthwise 3x3 2304", dw(2304, 4, 16, 3, 1)},
      {"efficientnet_v2_l/features.7.1 depthwise 3x3 3840", dw(3840, 4, 16, 3, 1)},
      {"convnext_large/features.0 4x4s4 3->192", conv(3, 128, 512, 192, 4, 4, 1, 0)},
      {"convnext_large/features.1 depthwise 7x7 192", dw(192, 32, 128, 7, 1)},
      {"convnext_large/features.3 depthwise 7x7 384", dw(384, 16, 64, 7, 1)},
      {"convnext_large/features.5 depthwise 7x7 768", dw(768, 8, 32, 7, 1)},
      {"convnext_large/features.7 depthwise 7x7 1536", dw(1536, 4, 16, 7, 1)},
  };
  return l;
}

constexpr double kPeakFlopsPerCore = 232e9;
constexpr double kBandwidth = 39e9;

bool use_cpu_clock() {
  const char* clock_env = std::getenv("OMNILOC_BENCH_CLOCK");
  return clock_env && std::strcmp(clock_env, "cpu") == 0;
}
// Seconds on the wall clock, or the process CPU time divided by the thread count.
double clock_seconds(bool cpu_clock) {
  if (!cpu_clock) return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return (ts.tv_sec + 1e-9 * ts.tv_nsec) / omniloc::num_threads();
}

// The packed GEMM panels for a 1x1 layer, where pack_conv_weights would keep the plain weights for the direct
// pointwise kernel (its in-run reference).
omniloc::kernels::PackedConvWeights pack_for_gemm(const ConvGeometry& g, const float* w) {
  omniloc::kernels::PackedConvWeights p;
  p.algorithm = ConvAlgorithm::Pointwise;
  p.out_channels = g.out_channels, p.in_per_group = g.in_channels, p.kernel_h = p.kernel_w = 1;
  p.groups.push_back(omniloc::kernels::pack_a({.m = g.out_channels, .k = g.in_channels, .lda = g.in_channels}, w,
                                              omniloc::kernels::packing_precision()));
  return p;
}

// packed: the inference path (weights packed once before timing, conv2d_forward_packed); winograd = false packs
// a Winograd-eligible layer for the im2col GEMM instead (the in-run reference for Winograd), and a 1x1 layer with
// few input channels for the GEMM instead of the direct pointwise kernel.
void run_layer(benchmark::State& state, const Layer& layer, ConvAlgorithm algo, bool packed = false,
               bool winograd = true) {
  const ConvGeometry& g = layer.g;
  omniloc::Rng rng(1);
  omniloc::Tensor x = omniloc::Tensor::randn({g.batch, g.in_channels, g.in_h, g.in_w}, rng);
  omniloc::Tensor w = omniloc::Tensor::randn({g.out_channels, g.in_per_group(), g.kernel_h, g.kernel_w}, rng);
  omniloc::Tensor b = omniloc::Tensor::randn({g.out_channels}, rng);
  omniloc::Tensor y = omniloc::Tensor::empty({g.batch, g.out_channels, g.out_h(), g.out_w()});
  const bool winograd_was = omniloc::kernels::conv_winograd_enabled();
  omniloc::kernels::set_conv_winograd(winograd_was && winograd);
  const omniloc::kernels::PackedConvWeights pw =
      !packed                                                              ? omniloc::kernels::PackedConvWeights{}
      : !winograd && omniloc::kernels::pointwise_direct_pays(g) ? pack_for_gemm(g, w.data())
                                                                           : omniloc::kernels::pack_conv_weights(g, w.data());
  omniloc::kernels::set_conv_winograd(winograd_was);
  auto forward = [&] {
    if (packed) omniloc::kernels::conv2d_forward_packed(g, x.data(), pw, w.data(), b.data(), y.data());
    else omniloc::kernels::conv2d_forward(g, x.data(), w.data(), b.data(), y.data(), algo);
  };
  forward();  // warm-up
  const bool cpu_clock = use_cpu_clock();
  double seconds = 0;
  for (auto _ : state) {
    const double t0 = clock_seconds(cpu_clock);
    forward();
    benchmark::DoNotOptimize(y.data());
    seconds += clock_seconds(cpu_clock) - t0;
  }
  const double flops = 2.0 * static_cast<double>(g.macs());
  const double per_iter = seconds / static_cast<double>(state.iterations());
  state.counters["GFLOP/s"] = flops / per_iter / 1e9;
  if (g.is_depthwise()) {
    const double bytes = 4.0 * static_cast<double>(x.numel() + y.numel() + w.numel());
    const double roofline = std::max(flops / (kPeakFlopsPerCore * omniloc::num_threads()), bytes / kBandwidth);
    state.counters["GB/s"] = bytes / per_iter / 1e9;
    state.counters["roofline_x"] = per_iter / roofline;
  }
  const bool direct = packed && !pw.pointwise_direct.empty();
  state.SetLabel(std::string(cpu_clock ? "cpu-clock " : "wall-clock ") + (packed ? "packed " : "") +
                 (direct ? "direct " : "") +
                 omniloc::kernels::conv_algorithm_name(packed                        ? pw.algorithm
                                                       : algo == ConvAlgorithm::Auto ? omniloc::kernels::choose_conv_algorithm(g)
                                                                                     : algo) +
                 " " + omniloc::kernels::isa_name(omniloc::kernels::active_isa()) + " threads " +
                 std::to_string(omniloc::num_threads()));
}


// Training: grad input or grad weight of a layer at batch kBackwardBatch (GFLOP/s = 2 * forward MACs / time: both
// have the forward's multiply-adds).
constexpr int64_t kBackwardBatch = 16;
enum class Grad { Input, Weight };

void run_backward(benchmark::State& state, const Layer& layer, Grad grad, ConvAlgorithm algo) {
  ConvGeometry g = layer.g;
  g.batch = kBackwardBatch;
  omniloc::Rng rng(1);
  omniloc::Tensor x = omniloc::Tensor::randn({g.batch, g.in_channels, g.in_h, g.in_w}, rng);
  omniloc::Tensor w = omniloc::Tensor::randn({g.out_channels, g.in_per_group(), g.kernel_h, g.kernel_w}, rng);
  omniloc::Tensor gy = omniloc::Tensor::randn({g.batch, g.out_channels, g.out_h(), g.out_w()}, rng);
  omniloc::Tensor out = grad == Grad::Input ? omniloc::Tensor::empty(x.shape()) : omniloc::Tensor::empty(w.shape());
  auto step = [&] {
    if (grad == Grad::Input) omniloc::kernels::conv2d_backward_input(g, gy.data(), w.data(), out.data(), algo);
    else omniloc::kernels::conv2d_backward_weight(g, x.data(), gy.data(), out.data(), algo);
  };
  step();  // warm-up
  const bool cpu_clock = use_cpu_clock();
  double seconds = 0;
  for (auto _ : state) {
    const double t0 = clock_seconds(cpu_clock);
    step();
    benchmark::DoNotOptimize(out.data());
    seconds += clock_seconds(cpu_clock) - t0;
  }
  state.counters["GFLOP/s"] = 2.0 * static_cast<double>(g.macs()) / (seconds / static_cast<double>(state.iterations())) / 1e9;
  state.SetLabel(std::string(cpu_clock ? "cpu-clock " : "wall-clock ") +
                 omniloc::kernels::conv_algorithm_name(algo == ConvAlgorithm::Auto
                                                           ? omniloc::kernels::choose_conv_algorithm(g)
                                                           : algo) +
                 " " + omniloc::kernels::isa_name(omniloc::kernels::active_isa()) + " threads " +
                 std::to_string(omniloc::num_threads()));
}

// An inverted residual's expansion (cin -> depthwise.in_channels, 1x1) and its depthwise conv.
struct ExpandDepthwiseBlock {
  std::string name;
  int64_t cin;
  ConvGeometry depthwise;
};
const std::vector<ExpandDepthwiseBlock>& expand_depthwise_blocks() {
  static const std::vector<ExpandDepthwiseBlock> b = {
      {"mobilenet_v3_large/features.2 16->64 dw3x3s2 64x256", 16, dw(64, 64, 256, 3, 2)},
      {"mobilenet_v3_large/features.3 24->72 dw3x3 32x128", 24, dw(72, 32, 128, 3, 1)},
      {"mobilenet_v3_large/features.4 24->72 dw5x5s2 32x128", 24, dw(72, 32, 128, 5, 2)},
      {"mobilenet_v3_large/features.7 40->240 dw3x3s2 16x64", 40, dw(240, 16, 64, 3, 2)},
      {"mobilenet_v3_large/features.12 112->672 dw3x3 8x32", 112, dw(672, 8, 32, 3, 1)},
      {"mobilenet_v3_large/features.14 160->960 dw5x5 4x16", 160, dw(960, 4, 16, 5, 1)},
  };
  return b;
}

void run_expand_depthwise(benchmark::State& state, const ExpandDepthwiseBlock& block, bool fused) {
  const ConvGeometry& gd = block.depthwise;
  const int64_t ce = gd.in_channels;
  ConvGeometry ge = conv(block.cin, gd.in_h, gd.in_w, ce, 1, 1);
  omniloc::Rng rng(1);
  omniloc::Tensor x = omniloc::Tensor::randn({1, block.cin, gd.in_h, gd.in_w}, rng);
  omniloc::Tensor we = omniloc::Tensor::randn({ce, block.cin, 1, 1}, rng), be = omniloc::Tensor::randn({ce}, rng);
  omniloc::Tensor wd = omniloc::Tensor::randn({ce, 1, gd.kernel_h, gd.kernel_w}, rng);
  omniloc::Tensor bd = omniloc::Tensor::randn({ce}, rng);
  omniloc::Tensor e = omniloc::Tensor::empty({1, ce, gd.in_h, gd.in_w});
  omniloc::Tensor y = omniloc::Tensor::empty({1, ce, gd.out_h(), gd.out_w()});
  const omniloc::kernels::PackedConvWeights pe = omniloc::kernels::pack_conv_weights(ge, we.data());
  const auto relu = omniloc::kernels::ConvActivation::Relu;
  auto forward = [&] {
    if (fused) {
      omniloc::kernels::expand_depthwise_forward({.depthwise = gd, .in_channels = block.cin, .x = x.data(),
                                                  .expand_weight = we.data(), .expand_bias = be.data(),
                                                  .expand_activation = relu, .depthwise_weight = wd.data(),
                                                  .depthwise_bias = bd.data(), .depthwise_activation = relu,
                                                  .y = y.data()});
    } else {
      omniloc::kernels::conv2d_forward_packed(ge, x.data(), pe, we.data(), be.data(), e.data(), relu);
      omniloc::kernels::conv2d_forward(gd, e.data(), wd.data(), bd.data(), y.data(), ConvAlgorithm::Auto, relu);
    }
  };
  forward();  // warm-up
  const bool cpu_clock = use_cpu_clock();
  double seconds = 0;
  for (auto _ : state) {
    const double t0 = clock_seconds(cpu_clock);
    forward();
    benchmark::DoNotOptimize(y.data());
    seconds += clock_seconds(cpu_clock) - t0;
  }
  const double flops = 2.0 * static_cast<double>(ge.macs() + gd.macs());
  state.counters["GFLOP/s"] = flops / (seconds / static_cast<double>(state.iterations())) / 1e9;
  state.SetLabel(std::string(cpu_clock ? "cpu-clock " : "wall-clock ") + (fused ? "fused " : "two kernels ") +
                 (omniloc::kernels::expand_depthwise_pays(gd) ? "(pays) " : "") +
                 omniloc::kernels::isa_name(omniloc::kernels::active_isa()) + " threads " +
                 std::to_string(omniloc::num_threads()));
}

const int kRegistered = [] {
  for (const ExpandDepthwiseBlock& block : expand_depthwise_blocks())
    for (bool fused : {true, false})
      benchmark::RegisterBenchmark((block.name + (fused ? "/expand_dw/fused" : "/expand_dw/two_kernels")).c_str(),
                                   [&block, fused](benchmark::State& s) { run_expand_depthwise(s, block, fused); })
          ->Unit(benchmark::kMicrosecond)
          ->UseRealTime();
  for (const Layer& layer : layers()) {
    benchmark::RegisterBenchmark((layer.name + "/auto").c_str(),
                                 [&layer](benchmark::State& s) { run_layer(s, layer, ConvAlgorithm::Auto); })
        ->Unit(benchmark::kMicrosecond)
        ->UseRealTime();
    const ConvAlgorithm chosen = omniloc::kernels::choose_conv_algorithm(layer.g);
    if (chosen == ConvAlgorithm::Im2colGemm || chosen == ConvAlgorithm::Pointwise)
      benchmark::RegisterBenchmark((layer.name + "/packed").c_str(),
                                   [&layer](benchmark::State& s) { run_layer(s, layer, ConvAlgorithm::Auto, true); })
          ->Unit(benchmark::kMicrosecond)
          ->UseRealTime();
    if (omniloc::kernels::winograd_supports(layer.g) || omniloc::kernels::pointwise_direct_pays(layer.g))
      benchmark::RegisterBenchmark((layer.name + (omniloc::kernels::pointwise_direct_pays(layer.g) ? "/packed_gemm"
                                                                                                 : "/packed_im2col"))
                                       .c_str(),
                                   [&layer](benchmark::State& s) {
        run_layer(s, layer, ConvAlgorithm::Auto, true, false);
      })->Unit(benchmark::kMicrosecond)->UseRealTime();
    // The direct grouped kernel on the stems' few input channels (groups 1).
    if (chosen == ConvAlgorithm::Im2colGemm && layer.g.groups == 1 && layer.g.in_channels <= 4 &&
        layer.g.out_channels <= 192)
      benchmark::RegisterBenchmark((layer.name + "/grouped").c_str(),
                                   [&layer](benchmark::State& s) { run_layer(s, layer, ConvAlgorithm::Grouped); })
          ->Unit(benchmark::kMicrosecond)
          ->UseRealTime();
    if (chosen != ConvAlgorithm::Im2colGemm)
      benchmark::RegisterBenchmark((layer.name + "/im2col_gemm").c_str(),
                                   [&layer](benchmark::State& s) { run_layer(s, layer, ConvAlgorithm::Im2colGemm); })
          ->Unit(benchmark::kMicrosecond)
          ->UseRealTime();
  }
  // Backward of the grouped layers (ResNeXt training), with the general im2col + GEMM path as the in-run reference.
  for (const Layer& layer : layers()) {
    if (omniloc::kernels::choose_conv_algorithm(layer.g) != ConvAlgorithm::Grouped) continue;
    for (Grad grad : {Grad::Input, Grad::Weight})
      for (ConvAlgorithm algo : {ConvAlgorithm::Auto, ConvAlgorithm::Im2colGemm}) {
        const std::string name = layer.name + "/N" + std::to_string(kBackwardBatch) +
                                 (grad == Grad::Input ? "/grad_input/" : "/grad_weight/") +
                                 (algo == ConvAlgorithm::Auto ? "auto" : "im2col_gemm");
        benchmark::RegisterBenchmark(name.c_str(), [&layer, grad, algo](benchmark::State& s) {
          run_backward(s, layer, grad, algo);
        })->Unit(benchmark::kMillisecond)->UseRealTime();
      }
  }
  return 0;
}();

}  // namespace

BENCHMARK_MAIN();
