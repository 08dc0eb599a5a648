// MobileNetV3's inverted residual with its expansion and depthwise conv fused into one kernel
// (InvertedResidual::fuses_expand_depthwise, kernels::expand_depthwise_forward) against the same block run layer
// by layer (block[i].forward, each conv on its own folded kernel): within 1e-5 of the output's largest magnitude,
// because the two paths sum the same products in different orders in FP32 (a relative error of a few 2^-24 per
// term; the kernel itself is checked exactly against the reference convolutions in
// tests/engine/test_conv2d_expand_depthwise.cpp). The same for the whole block in one kernel (blocks without
// squeeze-excitation). The parity with PyTorch at 3x128x512, where features.1-3 fuse, is test_backbones_parity's.
// And the profiler still sees every conv with the FLOP counter's MACs.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "engine/autograd.h"
#include "engine/ops.h"
#include "engine/random.h"
#include "layers/conv_norm_act.h"
#include "models/flops.h"
#include "models/mobilenet_v3.h"
#include "models/profile.h"

namespace omniloc {
namespace {

void randomise_batch_norms(Module& m, Rng& rng) {
  for (auto& [name, sub] : m.named_modules())
    if (auto* bn = dynamic_cast<BatchNorm2d*>(sub)) {
      for (Tensor* t : {&bn->weight, &bn->bias, &bn->running_mean})
        for (int64_t i = 0; i < t->numel(); ++i) t->data()[i] = rng.uniform(-0.5f, 0.5f) + (t == &bn->weight);
      for (int64_t i = 0; i < bn->running_var.numel(); ++i) bn->running_var.data()[i] = rng.uniform(0.5f, 1.5f);
    }
  m.weights_changed();
}

struct BlockCase {
  InvertedResidualConfig config;
  Shape input;
};

// For each case: a block with random BatchNorm statistics, in eval mode, whose inference forward on a random
// input must take the fused path `fuses` names and equal the block's layers run one by one, within 1e-5 of the
// output's largest magnitude (see the top).
template <class Fuses>
void expect_fused_equals_layers(const std::vector<BlockCase>& cases, Rng& rng, Fuses fuses) {
  for (const BlockCase& c : cases) {
    SCOPED_TRACE(shape_to_string(c.input) + " expanded " + std::to_string(c.config.expanded_channels));
    InvertedResidual block(c.config);
    randomise_batch_norms(block, rng);
    block.eval();
    NoGradGuard no_grad;
    const Tensor x = Tensor::uniform(c.input, rng, -1.0f, 1.0f);
    ASSERT_TRUE(fuses(block, x));
    const Tensor fused = block.forward(x);
    Tensor y = x;
    for (size_t i = 0; i < block.block.size(); ++i) y = block.block[i].forward(y);
    if (block.uses_residual()) y = ops::add(y, x);
    ASSERT_EQ(fused.shape(), y.shape());
    float scale = 0.0f;
    for (int64_t i = 0; i < y.numel(); ++i) scale = std::max(scale, std::fabs(y.data()[i]));
    for (int64_t i = 0; i < y.numel(); ++i) ASSERT_NEAR(fused.data()[i], y.data()[i], 1e-5f * scale) << "at " << i;
  }
}

TEST(MobileNetV3Fused, ExpandDepthwiseEqualsTheBlockLayerByLayer) {
  using C = InvertedResidualConfig;
  // features.2 of MobileNetV3-L (ReLU, stride 2) and a Hardswish stride-1 block with the shortcut, on maps whose
  // expanded size passes kernels::expand_depthwise_pays, odd sizes included.
  Rng rng(7);
  expect_fused_equals_layers({{C{16, 3, 64, 24, false, Activation::ReLU, 2}, {1, 16, 65, 131}},
                              {C{24, 3, 72, 24, false, Activation::Hardswish, 1}, {2, 24, 64, 120}},
                              {C{40, 3, 240, 80, false, Activation::Hardswish, 2}, {1, 40, 33, 70}}},
                             rng, [](InvertedResidual& b, const Tensor& x) { return b.fuses_expand_depthwise(x); });
}

// The whole block in one kernel (InvertedResidual::fuses_whole_block: no squeeze-excitation, the depthwise
// output at least kernels::kExpandDepthwiseProjectMinBytes): expansion or none, the shortcut or none, against
// the block layer by layer, the same 1e-5 bound.
TEST(MobileNetV3Fused, WholeBlockEqualsTheBlockLayerByLayer) {
  using C = InvertedResidualConfig;
  // features.1 (no expansion, shortcut), features.2 (stride 2) and features.3 (shortcut) of MobileNetV3-L at
  // 3x128x512, and a Hardswish block on odd sizes.
  Rng rng(10);
  expect_fused_equals_layers({{C{16, 3, 16, 16, false, Activation::ReLU, 1}, {1, 16, 64, 256}},
                              {C{16, 3, 64, 24, false, Activation::ReLU, 2}, {1, 16, 64, 256}},
                              {C{24, 3, 72, 24, false, Activation::ReLU, 1}, {1, 24, 32, 128}},
                              {C{24, 3, 72, 32, false, Activation::Hardswish, 1}, {2, 24, 41, 97}}},
                             rng, [](InvertedResidual& b, const Tensor& x) { return b.fuses_whole_block(x); });
  // Blocks with squeeze-excitation keep the projection apart (the scale needs the whole depthwise output).
  InvertedResidual se(C{24, 3, 72, 24, true, Activation::ReLU, 1});
  se.eval();
  NoGradGuard no_grad;
  EXPECT_FALSE(se.fuses_whole_block(Tensor::uniform({1, 24, 32, 128}, rng, -1.0f, 1.0f)));
}

TEST(MobileNetV3Fused, NotInTrainingModeNorOnSmallMaps) {
  InvertedResidual block(InvertedResidualConfig{16, 3, 64, 24, false, Activation::ReLU, 2});
  Rng rng(8);
  const Tensor big = Tensor::uniform({1, 16, 64, 256}, rng, -1.0f, 1.0f);
  {
    NoGradGuard no_grad;
    EXPECT_FALSE(block.fuses_expand_depthwise(big));  // training mode: the ops with their tape
  }
  block.eval();
  EXPECT_FALSE(block.fuses_expand_depthwise(big));  // eval, but grad mode on and the weights require grad
  NoGradGuard no_grad;
  EXPECT_TRUE(block.fuses_expand_depthwise(big));
  EXPECT_FALSE(block.fuses_expand_depthwise(Tensor::uniform({1, 16, 8, 16}, rng, -1.0f, 1.0f)));  // fits L2 anyway
  EXPECT_TRUE(block.fuses_whole_block(big));
  EXPECT_FALSE(block.fuses_whole_block(Tensor::uniform({1, 16, 32, 128}, rng, -1.0f, 1.0f)));
  block.train();
  EXPECT_FALSE(block.fuses_whole_block(big));
}

TEST(MobileNetV3Fused, ProfileSeesEveryConvWithTheFlopCountersMacs) {
  auto net = create_backbone("mobilenet_v3_large", 9);
  net->reset_parameters(3);
  net->eval();
  // 3x128x512, the paper's size: features.1-3 run as whole-block kernels, features.2 fused either way.
  const FlopReport flops = analyze_flops(*net, {.batch = 1, .height = 128, .width = 512});
  Rng rng(9);
  const Tensor x = Tensor::uniform({1, 3, 128, 512}, rng, 0.0f, 1.0f);
  const ProfileReport p = profile_forward(*net, x, {.warmup = 0, .runs = 2});
  EXPECT_EQ(p.macs, flops.macs);  // integer counts: equality
  std::vector<std::string> flop_layers, prof_layers;
  for (const auto& l : flops.layers)
    if (l.macs > 0) flop_layers.push_back(l.name + " " + std::to_string(l.macs));
  for (const auto& l : p.layers)
    if (l.macs > 0) prof_layers.push_back(l.name + " " + std::to_string(l.macs));
  EXPECT_EQ(prof_layers, flop_layers);
}

}  // namespace
}  // namespace omniloc
