// Module::prepare_inference: layers pack their weights once and release the plain copies the panels replace;
// the outputs are those of the ordinary eval-mode path, and a prepared layer refuses training and export
// with std::logic_error instead of reading released memory.
#include <gtest/gtest.h>

#include <cmath>

#include "engine/autograd.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/linear_bf16.h"
#include "engine/random.h"
#include "layers/cn_block.h"
#include "layers/conv2d.h"
#include "layers/conv_norm_act.h"
#include "layers/squeeze_excitation.h"
#include "batch_norm_test_util.h"
#include "test_util.h"

namespace omniloc {
namespace {

using test::randomize_bn;

Tensor eval_forward(Layer& layer, const Tensor& x) {
  NoGradGuard no_grad;
  return layer.forward(x);
}

void expect_refuses_training(Module& m, Tensor& released) {
  EXPECT_TRUE(m.inference_only());
  EXPECT_THROW(m.train(), std::logic_error);
  EXPECT_THROW(m.state_dict(), std::logic_error);
  EXPECT_THROW(m.weights_changed(), std::logic_error);
  EXPECT_THROW(m.load_state_dict({}), std::logic_error);
  EXPECT_THROW(released.data(), std::logic_error);
  EXPECT_NO_THROW(m.eval());  // what it is already
}

TEST(PrepareInference, ConvNormActPacksFoldsAndReleasesTheConvWeight) {
  Rng rng(5);
  for (int groups : {1, 16}) {  // a GEMM conv (panels replace everything) and a depthwise one (folded copy)
    Conv2dNormActivation c(ConvNormActConfig{.in_channels = 16, .out_channels = 16, .kernel = 3,
                                             .groups = groups, .activation = Activation::ReLU});
    randomize_bn(*c.bn(), rng);
    c.eval();
    const Tensor x = Tensor::randn({1, 16, 9, 13}, rng);
    const Tensor before = eval_forward(c, x);
    c.prepare_inference();
    EXPECT_FALSE(c.conv().weight.has_storage()) << "groups " << groups;
    EXPECT_EQ(c.conv().weight.shape(), (Shape{16, 16 / groups, 3, 3}));  // the shape stays for traces
    EXPECT_TRUE(c.bn()->weight.has_storage());                          // small, kept
    // The same folded weights packed the same way and the same kernels: identical bits.
    EXPECT_EQ(eval_forward(c, x).to_vector(), before.to_vector()) << "groups " << groups;
    // Grad mode on: nothing requires grad any more, so the inference path still runs.
    EXPECT_EQ(c.forward(x).to_vector(), before.to_vector()) << "groups " << groups;
    expect_refuses_training(c, c.conv().weight);
  }
}

TEST(PrepareInference, PlainConvReleasesOnlyWhatThePanelsHold) {
  Rng rng(6);
  Conv2d pointwise(Conv2dConfig{.in_channels = 8, .out_channels = 12});
  Conv2d depthwise(Conv2dConfig{.in_channels = 8, .out_channels = 8, .kernel_h = 3, .kernel_w = 3, .groups = 8});
  const Tensor x = Tensor::randn({1, 8, 7, 10}, rng);
  for (Conv2d* c : {&pointwise, &depthwise}) {
    c->eval();
    const Tensor before = eval_forward(*c, x);
    c->prepare_inference();
    EXPECT_EQ(eval_forward(*c, x).to_vector(), before.to_vector());
  }
  EXPECT_FALSE(pointwise.weight.has_storage());
  EXPECT_TRUE(depthwise.weight.has_storage());  // its direct kernel reads the plain weights
  expect_refuses_training(pointwise, pointwise.weight);
}

TEST(PrepareInference, ConvNeXtBlockReleasesBothLinears) {
  Rng rng(7);
  CNBlock block(CNBlockConfig{.dim = 16, .layer_scale = 0.5f}, rng);
  for (auto& [name, t] : block.named_parameters()) t->copy_(Tensor::randn(t->shape(), rng, 0.0f, 0.3f));
  block.eval();
  const Tensor x = Tensor::randn({1, 16, 6, 9}, rng);
  const Tensor before = eval_forward(block, x);
  block.prepare_inference();
  EXPECT_FALSE(block.pwconv1().weight.has_storage());
  EXPECT_FALSE(block.pwconv2().weight.has_storage());
  EXPECT_TRUE(block.dwconv().weight.has_storage());
  EXPECT_EQ(eval_forward(block, x).to_vector(), before.to_vector());
  expect_refuses_training(block, block.pwconv2().weight);
}

// In BF16 inference a vector-input conv (a squeeze-excitation's) runs the BF16 GEMV on its weights rounded to
// bfloat16: exactly kernels::linear_forward_bf16 on the same rows, for a batch of pooled vectors; back in FP32
// the plain GEMV's bits again.
TEST(PrepareInference, VectorInputConvRunsTheBf16GemvInBf16Inference) {
  Rng rng(9);
  Conv2d fc(Conv2dConfig{.in_channels = 480, .out_channels = 120, .vector_input = true});
  fc.weight.copy_(Tensor::randn(fc.weight.shape(), rng, 0.0f, 0.1f));
  fc.bias.copy_(Tensor::randn(fc.bias.shape(), rng, 0.0f, 0.1f));
  fc.eval();
  const Tensor v = Tensor::randn({3, 480, 1, 1}, rng);
  const Tensor fp32 = eval_forward(fc, v);
  {
    const kernels::ScopedPackingPrecision bf16(kernels::Precision::Bf16);
    const kernels::LinearWeightsBf16 rows(fc.weight.data(), 120, 480);
    std::vector<float> want(3 * 120);
    kernels::linear_forward_bf16(rows, v.data(), 3, fc.bias.data(), want.data());
    const std::vector<float> got = eval_forward(fc, v).to_vector();
    EXPECT_EQ(got, want);
    EXPECT_NE(got, fp32.to_vector());  // the weights were rounded
  }
  EXPECT_EQ(eval_forward(fc, v).to_vector(), fp32.to_vector());
}

// A squeeze-excitation's 1x1 convs see one pixel per image: they keep their plain weights for the
// matrix-vector product (Conv2dConfig::vector_input) instead of GEMM panels, wide ones (fc1 here has 480 inputs,
// past the direct pointwise kernel's 256) included, and give the unprepared block's bits. A plain 1x1 conv of the
// same shape releases its weights and runs a single pixel on the panels (sgemv_packed_panels).
TEST(PrepareInference, SqueezeExcitationKeepsPlainWeightsForItsVectors) {
  Rng rng(8);
  SqueezeExcitation se(SqueezeExcitationConfig{.channels = 480, .squeeze_channels = 120});
  for (auto& [name, t] : se.named_parameters()) t->copy_(Tensor::randn(t->shape(), rng, 0.0f, 0.1f));
  se.eval();
  const Tensor x = Tensor::randn({2, 480, 5, 7}, rng);
  const Tensor before = eval_forward(se, x);
  se.prepare_inference();
  EXPECT_TRUE(se.fc1.weight.has_storage());
  EXPECT_TRUE(se.fc2.weight.has_storage());
  EXPECT_EQ(eval_forward(se, x).to_vector(), before.to_vector());
  EXPECT_TRUE(se.inference_only());

  Conv2d wide(Conv2dConfig{.in_channels = 480, .out_channels = 120});
  wide.weight.copy_(se.fc1.weight);
  wide.bias.copy_(se.fc1.bias);
  wide.eval();
  const Tensor v = Tensor::randn({1, 480, 1, 1}, rng);
  const Tensor want = eval_forward(wide, v);
  wide.prepare_inference();
  EXPECT_FALSE(wide.weight.has_storage());
  // Another summation order than the plain GEMV's: each within the classical bound of a sum of 480 products,
  // 480 * 2^-24 * sum |w x| (for either order, so twice that between them).
  const std::vector<float> got = eval_forward(wide, v).to_vector(), expected = want.to_vector();
  const std::vector<float> w = se.fc1.weight.to_vector(), vx = v.to_vector();
  ASSERT_EQ(got.size(), 120u);
  for (size_t i = 0; i < got.size(); ++i) {
    double magnitude = 0.0;
    for (size_t p = 0; p < 480; ++p) magnitude += std::abs(double(w[i * 480 + p]) * vx[p]);
    EXPECT_NEAR(got[i], expected[i], 2.0 * 480 * std::ldexp(1.0, -24) * magnitude) << i;
  }
}

}  // namespace
}  // namespace omniloc
