// engine/autograd: what the tape keeps. A training forward should keep only what the backwards read (a
// convolution's input, a BatchNorm's input and statistics, ...), the recomputable intermediates (a BatchNorm's
// output and the activation of it, an SE product, a residual sum) as recipes, and free each closure's saved
// tensors once it ran. The tests count the engine's live storage bytes after the forward against a bound
// computed from the activation size, and check that recomputation changes no gradient bit.
#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "engine/autograd.h"
#include "engine/ops.h"
#include "engine/random.h"

namespace omniloc {
namespace {

struct Unit {
  Tensor w, gamma, beta, running_mean, running_var;
};

// A small training net: `units` of conv 3x3 (C -> C, pad 1) -> BatchNorm (batch statistics) -> activation;
// with `mobile`, Hardswish and an SE-like gate (global average pool -> hardsigmoid -> mul) and a residual sum
// every second unit (MobileNetV3's pattern); else ReLU (ResNet's).
struct SmallNet {
  std::vector<Unit> units;
  bool mobile = false;

  SmallNet(int n_units, int64_t channels, bool mobile_pattern, Rng& rng) : mobile(mobile_pattern) {
    for (int i = 0; i < n_units; ++i) {
      Unit u;
      u.w = Tensor::randn({channels, channels, 3, 3}, rng, 0.0f, 0.2f).set_requires_grad(true);
      u.gamma = Tensor::uniform({channels}, rng, 0.5f, 1.5f).set_requires_grad(true);
      u.beta = Tensor::uniform({channels}, rng, -0.5f, 0.5f).set_requires_grad(true);
      u.running_mean = Tensor::zeros({channels});
      u.running_var = Tensor::ones({channels});
      units.push_back(u);
    }
  }

  std::vector<Tensor> parameters() const {
    std::vector<Tensor> p;
    for (const Unit& u : units) p.insert(p.end(), {u.w, u.gamma, u.beta});
    return p;
  }

  Tensor loss(const Tensor& input) {
    Tensor x = input;
    for (size_t i = 0; i < units.size(); ++i) {
      Unit& u = units[i];
      Tensor y = ops::conv2d(x, u.w, Tensor(), {.pad_h = 1, .pad_w = 1});
      y = ops::batch_norm(y, u.gamma, u.beta, u.running_mean, u.running_var, {.training = true});
      if (mobile) {
        y = ops::hardswish(y);
        const Tensor gate = ops::hardsigmoid(ops::adaptive_avg_pool2d(y, 1, 1));
        y = ops::mul(y, gate);
        if (i % 2 == 1) y = ops::add(y, x);
      } else {
        y = ops::relu(y);
      }
      x = y;
    }
    return ops::mean(ops::mul(x, x));
  }
};

struct StepResult {
  double live_after_forward = 0;  // bytes of live storage the forward added (the tape's saved tensors)
  float loss = 0;
  std::vector<std::vector<float>> grads;
};

StepResult run_step(SmallNet& net, const Tensor& input) {
  for (Tensor& p : net.parameters()) p.zero_grad();
  release_cached_storage();
  const double before = static_cast<double>(storage_bytes_in_use());
  Tensor loss = net.loss(input);
  release_cached_storage();  // count live buffers only, not the freed ones the cache keeps for reuse
  StepResult r;
  r.live_after_forward = static_cast<double>(storage_bytes_in_use()) - before;
  r.loss = loss.item();
  loss.backward();
  for (const Tensor& p : net.parameters()) r.grads.push_back(p.grad().to_vector());
  return r;
}

void expect_same_bits(const StepResult& a, const StepResult& b) {
  EXPECT_EQ(std::memcmp(&a.loss, &b.loss, sizeof(float)), 0);
  ASSERT_EQ(a.grads.size(), b.grads.size());
  for (size_t i = 0; i < a.grads.size(); ++i) {
    ASSERT_EQ(a.grads[i].size(), b.grads[i].size());
    EXPECT_EQ(std::memcmp(a.grads[i].data(), b.grads[i].data(), a.grads[i].size() * sizeof(float)), 0)
        << "gradient of parameter " << i;
  }
}

class RecomputeSetting {
 public:
  explicit RecomputeSetting(bool on) : previous_(saved_tensor_recompute()) { set_saved_tensor_recompute(on); }
  ~RecomputeSetting() { set_saved_tensor_recompute(previous_); }

 private:
  bool previous_;
};

constexpr int kUnits = 6;
constexpr int64_t kN = 2, kC = 8, kH = 16, kW = 16;
constexpr double kActivationBytes = kN * kC * kH * kW * sizeof(float);

// ReLU net. With recomputation the forward keeps one activation per unit (the convolution's output, which
// BatchNorm's backward reads; the BatchNorm output and the ReLU of it are recipes). Without it, two (ReLU
// keeps its output, which is the next convolution's saved input: one buffer for both). The tape of earlier
// sessions kept three (every op's output) and more. Allowance: a quarter activation for the scalars.
TEST(AutogradMemory, ReluNetKeepsOneActivationPerUnitAndRecomputeChangesNoBit) {
  Rng rng(3);
  SmallNet net(kUnits, kC, false, rng);
  const Tensor input = Tensor::randn({kN, kC, kH, kW}, rng);
  StepResult with, without;
  {
    RecomputeSetting on(true);
    with = run_step(net, input);
  }
  {
    RecomputeSetting off(false);
    without = run_step(net, input);
  }
  EXPECT_LE(with.live_after_forward, kUnits * kActivationBytes + kActivationBytes / 4);
  EXPECT_GE(with.live_after_forward, kUnits * kActivationBytes);  // the conv outputs are needed: kept
  EXPECT_LE(without.live_after_forward, 2 * kUnits * kActivationBytes + kActivationBytes / 4);
  expect_same_bits(with, without);
}

// MobileNetV3-like net: conv -> BN -> Hardswish -> SE gate multiply (+ residual every second unit). With
// recomputation the BN output, the Hardswish of it and the gated product are recipes (4 passes: affine,
// Hardswish, the gate's hardsigmoid, the multiply): one activation per unit (the convolution outputs), plus
// each residual sum, whose recipe would cost 9 passes (more than kMaxRecomputeDepth) and is kept instead.
// Without: Hardswish keeps its input (the BN output), the SE multiply and the next convolution the Hardswish
// output, the residual sum is the next conv's input: more than two per unit.
TEST(AutogradMemory, MobileNetPatternRecomputesIntermediatesBitForBit) {
  Rng rng(4);
  SmallNet net(kUnits, kC, true, rng);
  const Tensor input = Tensor::randn({kN, kC, kH, kW}, rng);
  StepResult with, without;
  {
    RecomputeSetting on(true);
    with = run_step(net, input);
  }
  {
    RecomputeSetting off(false);
    without = run_step(net, input);
  }
  EXPECT_LE(with.live_after_forward, (kUnits + kUnits / 2) * kActivationBytes + kActivationBytes / 4);
  EXPECT_GT(without.live_after_forward, 2 * kUnits * kActivationBytes);
  expect_same_bits(with, without);
}

// The registry of recipes must not outlive the forward, and a second step must see the same figures (nothing
// accumulates across steps: closures and their saved tensors are freed as backward passes them).
TEST(AutogradMemory, NothingOutlivesTheStep) {
  Rng rng(5);
  SmallNet net(kUnits, kC, true, rng);
  const Tensor input = Tensor::randn({kN, kC, kH, kW}, rng);
  const StepResult first = run_step(net, input);
  release_cached_storage();
  const size_t after_first = storage_bytes_in_use();
  const StepResult second = run_step(net, input);
  release_cached_storage();
  EXPECT_EQ(first.live_after_forward, second.live_after_forward);
  EXPECT_EQ(storage_bytes_in_use(), after_first);
  EXPECT_EQ(tape_size(), 0u);
}

// A shared recipe (a convolution's) runs once however many saved tensors read it, serves them all the same
// buffer, and lets it go with the last of them.
TEST(AutogradMemory, SharedRecipeRunsOncePerBackwardAndFreesWithItsLastReader) {
  RecomputeSetting on(true);
  const Shape shape{4, 8192};  // 128 KiB
  int fills = 0;
  SavedTensor a, b;
  {
    Tensor y = Tensor::full(shape, 0.0f);
    register_recompute(
        y, 1,
        [&fills](float* out) {
          ++fills;
          for (int i = 0; i < 4 * 8192; ++i) out[i] = static_cast<float>(i % 97);
        },
        /*shared=*/true);
    a = SavedTensor(y);
    b = SavedTensor(y.view({8192, 4}));  // a view of the same buffer: the same recipe, its own shape
  }
  clear_tape();  // the forward is over: the registry lets go of the recipe
  ASSERT_TRUE(a.recomputed());
  ASSERT_TRUE(b.recomputed());
  release_cached_storage();
  const size_t live_before = storage_bytes_live();
  const Tensor va = a.values();
  const Tensor vb = b.values();
  EXPECT_EQ(fills, 1);
  EXPECT_EQ(va.data(), vb.data());
  EXPECT_EQ(vb.shape(), (Shape{8192, 4}));
  EXPECT_EQ(va.data()[1000], static_cast<float>(1000 % 97));
  EXPECT_EQ(storage_bytes_live() - live_before, 4u * 8192u * sizeof(float));
  a = SavedTensor();
  EXPECT_EQ(b.values().data(), va.data());  // still held by b
  EXPECT_EQ(fills, 1);
}

// ResNet's bottleneck (1x1 256 -> 64, 3x3 64 -> 64, 1x1 64 -> 256, each with BatchNorm; residual sum, ReLU).
// The last convolution costs 64 multiply-adds per output element and its output is 4x its input, so it is
// recomputed (autograd.h conv_recompute_max_macs) instead of kept for the BatchNorm after it: the forward keeps
// exactly one such output less per block, and no gradient bit changes.
TEST(AutogradMemory, BottleneckRecomputesTheExpandingConvolutionBitForBit) {
  constexpr int64_t kWide = 256, kNarrow = 64, kBatch = 2, kSide = 4;
  constexpr int kBlocks = 3;
  Rng rng(6);
  struct Bn {
    Tensor gamma, beta, mean, var;
  };
  auto make_bn = [&](int64_t c) {
    return Bn{Tensor::uniform({c}, rng, 0.5f, 1.5f).set_requires_grad(true),
              Tensor::uniform({c}, rng, -0.5f, 0.5f).set_requires_grad(true), Tensor::zeros({c}), Tensor::ones({c})};
  };
  struct Block {
    Tensor w1, w2, w3;
    Bn b1, b2, b3;
  };
  std::vector<Block> blocks;
  std::vector<Tensor> params;
  for (int i = 0; i < kBlocks; ++i) {
    Block b{Tensor::randn({kNarrow, kWide, 1, 1}, rng, 0.0f, 0.1f).set_requires_grad(true),
            Tensor::randn({kNarrow, kNarrow, 3, 3}, rng, 0.0f, 0.05f).set_requires_grad(true),
            Tensor::randn({kWide, kNarrow, 1, 1}, rng, 0.0f, 0.1f).set_requires_grad(true), make_bn(kNarrow),
            make_bn(kNarrow), make_bn(kWide)};
    params.insert(params.end(), {b.w1, b.w2, b.w3, b.b1.gamma, b.b1.beta, b.b2.gamma, b.b2.beta, b.b3.gamma,
                                 b.b3.beta});
    blocks.push_back(b);
  }
  const Tensor input = Tensor::randn({kBatch, kWide, kSide, kSide}, rng);
  auto bn = [](const Tensor& x, Bn& b) {
    return ops::batch_norm(x, b.gamma, b.beta, b.mean, b.var, {.training = true});
  };
  auto step = [&](int max_macs) {
    const int previous = conv_recompute_max_macs();
    set_conv_recompute_max_macs(max_macs);
    for (Tensor& p : params) p.zero_grad();
    release_cached_storage();
    const size_t before = storage_bytes_live();
    Tensor x = input;
    for (Block& b : blocks) {
      Tensor y = ops::relu(bn(ops::conv2d(x, b.w1, Tensor(), {}), b.b1));
      y = ops::relu(bn(ops::conv2d(y, b.w2, Tensor(), {.pad_h = 1, .pad_w = 1}), b.b2));
      y = bn(ops::conv2d(y, b.w3, Tensor(), {}), b.b3);
      x = ops::relu(ops::add(y, x));
    }
    Tensor loss = ops::mean(ops::mul(x, x));
    x = Tensor();
    StepResult r;
    r.live_after_forward = static_cast<double>(storage_bytes_live() - before);
    r.loss = loss.item();
    loss.backward();
    for (const Tensor& p : params) r.grads.push_back(p.grad().to_vector());
    set_conv_recompute_max_macs(previous);
    return r;
  };
  RecomputeSetting on(true);
  const StepResult kept = step(0), recomputed = step(kDefaultConvRecomputeMaxMacs);
  const double wide_bytes = kBatch * kWide * kSide * kSide * sizeof(float);
  EXPECT_EQ(kept.live_after_forward - recomputed.live_after_forward, kBlocks * wide_bytes);
  expect_same_bits(kept, recomputed);
}

}  // namespace
}  // namespace omniloc
