// EfficientNetV2 and ConvNeXt against torchvision (tests/python/ref_models2.py "reference"): eval-mode logits
// and descriptors of efficientnet_v2_s, efficientnet_v2_l, convnext_tiny and convnext_large, each at 3x128x512
// and 3x64x96, with random weights on which every branch matters: every bias and affine random, ConvNeXt
// layer_scale U(0.1, 0.3), unit-gain Linear weights, BN running statistics calibrated at 128x512 layer by layer
// in one eval-mode pass and then mildly perturbed, small gammas on the BN closing each residual branch
// (ref_models2.randomise says why: the former draw sent EfficientNetV2-L to 1e8..1e16).
//
// Reference: PyTorch in float64 on the float32 weights and input. The oracle refuses a draw on which float32
// PyTorch is more than 2e-5 x max(1, max|ref|) off float64, or whose outputs reach 1e3 (measured on this draw:
// 1.4e-7..2e-6 relative; max|logits| 2.2..12, max|descriptor| 0.7..4.4); so the draw is well conditioned and
// 1e-4 is a test of omniloc.
//
// Tolerance: max|diff| <= 1e-4 x max(1, max|ref|) (the rule, relative to the output's scale):
// float32 sums over up to ~80 blocks in another order than PyTorch's, with BN folded here and not there, drift
// by a few 1e-6 relative per layer; any wrong formula, index or missing term is O(1e-2..1) of the scale, since
// each residual branch contributes 10-30 %. Same top-1.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>

#include "engine/autograd.h"
#include "engine/ops.h"
#include "engine/random.h"
#include "engine/safetensors.h"
#include "layers/cn_block.h"
#include "layers/conv2d.h"
#include "layers/linear.h"
#include "layers/mbconv.h"
#include "models/backbone.h"
#include "models/convnext.h"
#include "models/efficientnet_v2.h"
#include "models/state_dict.h"
#include "test_util.h"

namespace omniloc {
namespace {

using test::argmax_row;

TEST(EfficientNetConvNeXtParity, EvalLogitsAndDescriptorsMatchTorchvision) {
  ASSERT_TRUE(test::have_torch());
  const std::string dir = test::temp_dir();
  const std::vector<std::string> archs = {"efficientnet_v2_s", "efficientnet_v2_l", "convnext_tiny",
                                          "convnext_large"};
  const std::vector<std::pair<int, int>> sizes = {{128, 512}, {64, 96}};
  std::vector<std::string> args = {"reference", dir, "128x512,64x96"};
  args.insert(args.end(), archs.begin(), archs.end());
  test::run_python("ref_models2.py", args);  // one torch process for all four

  for (const auto& arch : archs) {
    SCOPED_TRACE(arch);
    auto net = create_backbone(arch, 9);
    const std::string weights = dir + "/" + arch + ".weights.safetensors";
    load_state_dict_from_safetensors(*net, read_safetensors(weights),
                                     {.source = weights, .allow_missing_num_batches_tracked = true});
    std::remove(weights.c_str());  // up to 790 MB
    net->eval();
    for (const auto& [h, w] : sizes) {
      SCOPED_TRACE(std::to_string(h) + "x" + std::to_string(w));
      const std::string io = dir + "/" + arch + "_" + std::to_string(h) + "x" + std::to_string(w) + ".io.safetensors";
      const SafetensorsFile ref = read_safetensors(io);
      const Tensor x = test::oracle(ref, "input");
      const Tensor logits = test::oracle(ref, "logits");
      const Tensor descriptor = test::oracle(ref, "descriptor");
      ASSERT_EQ(x.shape(), (Shape{1, 3, h, w}));
      NoGradGuard no_grad;
      const BackboneOutput out = net->forward(x);
      ASSERT_EQ(out.logits.shape(), logits.shape());
      ASSERT_EQ(out.descriptor.shape(), descriptor.shape());
      EXPECT_EQ(out.descriptor.size(1), net->descriptor_size());
      EXPECT_TRUE(test::close_to_scale(out.logits, logits, 1e-4));
      EXPECT_TRUE(test::close_to_scale(out.descriptor, descriptor, 1e-4));
      EXPECT_EQ(argmax_row(out.logits, 0), argmax_row(logits, 0));
    }
  }
}

// The NCHW fast path of CNBlock (LayerNorm over channels, Linears as 1x1 GEMMs) against the literal
// torchvision path (permute, nn.LayerNorm over the last dim, Linear, permute back), in eval mode. Both are
// float32 with the same reductions in a different order: 1e-5 of the output's scale.
TEST(CNBlock, FastPathEqualsReferencePath) {
  Rng rng(7);
  Rng block_rng(1);
  CNBlock block(CNBlockConfig{.dim = 24, .layer_scale = 1e-6f, .stochastic_depth_prob = 0.3f}, block_rng);
  for (auto& [name, t] : block.named_parameters()) *t = Tensor::randn(t->shape(), rng, 0.0f, 0.5f);
  block.eval();
  const Tensor x = Tensor::randn({2, 24, 9, 13}, rng);
  NoGradGuard no_grad;
  const Tensor fast = block.forward(x);
  const Tensor literal = block.forward_reference(x);
  EXPECT_TRUE(test::close_to_scale(fast, literal, 1e-5));
  // And the branch matters: the output is not the input.
  EXPECT_FALSE(test::close_to_scale(fast, x, 1e-3));
}

std::string keys_file_body(const std::string& arch) {
  // CI lays shared/ beside the clone, as here.
  const std::string keys = std::string(OMNILOC_SOURCE_DIR) + "/../shared/arch-keys/" + arch + ".keys.txt";
  std::ifstream f(keys);
  EXPECT_TRUE(f.good()) << "missing " << keys;
  std::ostringstream body;
  std::string line;
  while (std::getline(f, line))
    if (!line.empty() && line[0] != '#') body << line << "\n";
  return body.str();
}

TEST(EfficientNetConvNeXtStateDict, ExpectedKeysEqualTorchvisionLists) {
  for (const std::string arch : {"efficientnet_v2_l", "convnext_large"}) {
    SCOPED_TRACE(arch);
    auto net = create_backbone(arch, 9);
    std::string mine = format_state_entries(expected_state_dict(*net));
    if (!mine.empty() && mine.back() != '\n') mine += "\n";
    EXPECT_EQ(mine, keys_file_body(arch));
  }
}

// torchvision's initialisers (known distributions): ConvNeXt trunc_normal(std 0.02) conv/linear weights with
// zero biases and layer_scale 1e-6; EfficientNetV2 kaiming_normal(fan_out) convs (std sqrt(2 / fan_out)),
// Linear U(+-1/sqrt(out)), BN 1/0. Sample standard deviations over >= 1e5 draws are within 3% of the target.
TEST(EfficientNetConvNeXtInit, ResetParametersFollowsTorchvision) {
  auto cn = create_backbone("convnext_tiny", 9);
  cn->reset_parameters(3);
  auto* c = dynamic_cast<ConvNeXt*>(cn.get());
  ASSERT_NE(c, nullptr);
  CNBlock& b = *c->blocks().at(5);
  auto stddev = [](const Tensor& t) {
    double s = 0, s2 = 0;
    for (float v : t.to_vector()) {
      s += v;
      s2 += double(v) * v;
    }
    const double n = static_cast<double>(t.numel());
    return std::sqrt(s2 / n - (s / n) * (s / n));
  };
  EXPECT_NEAR(stddev(b.pwconv1().weight), 0.02, 0.02 * 0.03);
  for (float v : b.layer_scale.to_vector()) EXPECT_FLOAT_EQ(v, 1e-6f);
  for (float v : b.pwconv1().bias.to_vector()) EXPECT_EQ(v, 0.0f);

  auto en = create_backbone("efficientnet_v2_s", 9);
  en->reset_parameters(4);
  for (auto& [name, m] : en->named_modules()) {
    if (name == "features.6.0.block.0.0") {  // 1x1 expand 160 -> 960: fan_out = 960
      auto* conv = dynamic_cast<Conv2d*>(m);
      ASSERT_NE(conv, nullptr);
      EXPECT_NEAR(stddev(conv->weight), std::sqrt(2.0 / 960.0), std::sqrt(2.0 / 960.0) * 0.03);
    }
  }
  auto* e = dynamic_cast<EfficientNetV2*>(en.get());
  ASSERT_NE(e, nullptr);
  const float range = 1.0f / std::sqrt(9.0f);
  for (float v : e->classifier.get<Linear>(1).weight.to_vector()) {
    EXPECT_GE(v, -range);
    EXPECT_LE(v, range);
  }
}

TEST(EfficientNetConvNeXtShapes, AnySizeAndClearErrors) {
  auto net = create_backbone("efficientnet_v2_s", 5);
  net->eval();
  Rng rng(2);
  NoGradGuard no_grad;
  const BackboneOutput out = net->forward(Tensor::uniform({2, 3, 40, 72}, rng, 0.0f, 1.0f));
  EXPECT_EQ(out.logits.shape(), (Shape{2, 5}));
  EXPECT_EQ(out.descriptor.shape(), (Shape{2, 1280}));
  EXPECT_THROW(net->forward(Tensor::zeros({1, 4, 64, 64})), std::invalid_argument);
  auto cn = create_backbone("convnext_tiny", 3);
  EXPECT_THROW(cn->forward(Tensor::zeros({1, 3, 16, 64})), std::invalid_argument);
  EXPECT_THROW(create_backbone("convnext_huge", 9), std::invalid_argument);
  // Stochastic depth rates as torchvision computes them: ConvNeXt 0.1 * i / (B - 1), last block 0.1.
  auto* c = dynamic_cast<ConvNeXt*>(cn.get());
  ASSERT_NE(c, nullptr);
  EXPECT_FLOAT_EQ(c->blocks().back()->stochastic_depth.p(), 0.1f);
  EXPECT_FLOAT_EQ(c->blocks().front()->stochastic_depth.p(), 0.0f);
}

}  // namespace
}  // namespace omniloc
