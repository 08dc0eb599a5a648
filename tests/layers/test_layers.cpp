// Layer unit tests: Sequential naming, BN folding equals the unfolded pair (and is invalidated), SE against
// its definition written out, num_batches_tracked counting.
#include <gtest/gtest.h>

#include "engine/autograd.h"
#include "engine/ops.h"
#include "engine/random.h"
#include "layers/activation.h"
#include "layers/conv_norm_act.h"
#include "layers/linear.h"
#include "layers/pooling.h"
#include "layers/sequential.h"
#include "layers/squeeze_excitation.h"
#include "batch_norm_test_util.h"
#include "test_util.h"

namespace omniloc {
namespace {

using test::randomize_bn;

TEST(Sequential, RegistersChildrenByIndexIncludingParameterFreeOnes) {
  Sequential s;
  s.add<Linear>(4, 3);
  s.add<ActivationLayer>(Activation::ReLU);
  s.add<Linear>(3, 2, false);
  std::vector<std::string> names;
  for (auto& [n, t] : s.named_tensors()) names.push_back(n);
  EXPECT_EQ(names, (std::vector<std::string>{"0.weight", "0.bias", "2.weight"}));
  EXPECT_EQ(s.get<Linear>(2).out_features(), 2);
  EXPECT_THROW(s.get<Linear>(1), std::logic_error);
}

TEST(Conv2dNormActivation, FoldedEvalEqualsUnfoldedAndIsInvalidatedByWeightChanges) {
  Rng rng(3);
  Conv2dNormActivation c(ConvNormActConfig{.in_channels = 6, .out_channels = 8, .kernel = 3, .stride = 2,
                                           .groups = 2, .activation = Activation::Hardswish});
  randomize_bn(*c.bn(), rng);
  c.eval();
  const Tensor x = Tensor::randn({2, 6, 9, 11}, rng);
  auto unfolded = [&] {
    NoGradGuard g;
    return apply_activation(Activation::Hardswish, c.bn()->forward(c.conv().forward(x)));
  };
  Tensor folded;
  {
    NoGradGuard g;
    folded = c.forward(x);
  }
  EXPECT_TRUE(c.fold().valid());
  // Folding reorders one multiply per weight: float32 rounding of outputs of size ~3, so 1e-5 relative.
  EXPECT_TRUE(test::close_to_scale(folded, unfolded(), 1e-5));
  // A changed BN is seen only after weights_changed() (or train/eval/load_state_dict).
  c.bn()->running_mean.fill_(0.5f);
  c.weights_changed();
  EXPECT_FALSE(c.fold().valid());
  {
    NoGradGuard g;
    folded = c.forward(x);
  }
  EXPECT_TRUE(test::close_to_scale(folded, unfolded(), 1e-5));
  // Under grad mode with parameters requiring grad the unfolded path runs, so gradients reach the BN.
  Tensor y = c.forward(x);
  ops::sum(y).backward();
  EXPECT_TRUE(c.bn()->weight.grad().defined());
}

TEST(BatchNorm2d, CountsTrainingBatchesOnly) {
  Rng rng(4);
  BatchNorm2d bn(3);
  const Tensor x = Tensor::randn({2, 3, 4, 4}, rng);
  bn.train();
  bn.forward(x);
  bn.forward(x);
  bn.eval();
  bn.forward(x);
  EXPECT_EQ(bn.batches_tracked(), 2);
  std::vector<std::string> names;
  for (auto& [n, t] : bn.named_tensors()) names.push_back(n);
  EXPECT_EQ(names, (std::vector<std::string>{"weight", "bias", "running_mean", "running_var", "num_batches_tracked"}));
}

TEST(SqueezeExcitation, MatchesItsDefinitionWrittenOut) {
  Rng rng(5);
  SqueezeExcitation se(SqueezeExcitationConfig{.channels = 6, .squeeze_channels = 3});
  se.fc1.bias.copy_(Tensor::randn({3}, rng));
  se.fc2.bias.copy_(Tensor::randn({6}, rng));
  const Tensor x = Tensor::randn({2, 6, 5, 7}, rng);
  NoGradGuard g;
  const Tensor y = se.forward(x);
  // Written out in double: mean over pixels, fc1, ReLU, fc2, hardsigmoid, scale.
  const auto xv = x.to_vector(), w1 = se.fc1.weight.to_vector(), b1 = se.fc1.bias.to_vector(),
             w2 = se.fc2.weight.to_vector(), b2 = se.fc2.bias.to_vector();
  std::vector<float> expect(xv.size());
  for (int n = 0; n < 2; ++n) {
    double m[6], h[3];
    for (int c = 0; c < 6; ++c) {
      m[c] = 0;
      for (int i = 0; i < 35; ++i) m[c] += xv[(n * 6 + c) * 35 + i];
      m[c] /= 35;
    }
    for (int s = 0; s < 3; ++s) {
      h[s] = b1[s];
      for (int c = 0; c < 6; ++c) h[s] += w1[s * 6 + c] * m[c];
      h[s] = std::max(0.0, h[s]);
    }
    for (int c = 0; c < 6; ++c) {
      double z = b2[c];
      for (int s = 0; s < 3; ++s) z += w2[c * 3 + s] * h[s];
      const double gate = std::min(6.0, std::max(0.0, z + 3)) / 6;
      for (int i = 0; i < 35; ++i) expect[(n * 6 + c) * 35 + i] = static_cast<float>(xv[(n * 6 + c) * 35 + i] * gate);
    }
  }
  // float32 vs double of a 6-term dot product and a mean of 35: 1e-5 relative.
  EXPECT_TRUE(test::all_close(y.to_vector(), expect, 1e-5, 1e-5));
}

}  // namespace
}  // namespace omniloc
