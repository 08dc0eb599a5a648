// The backbones against torchvision (tests/python/ref_models.py): eval-mode logits and descriptors of AlexNet,
// ResNet-152, ResNeXt-101 64x4d and MobileNetV3-L at 3x128x512 and a second size, then training-mode forward,
// every parameter gradient and the running-statistic update of MobileNetV3-L and ResNet-18.
//
// Tolerances. Eval outputs: max|diff| <= 1e-4 x max(1, max|ref|) (the rule) against PyTorch run in
// float64 (the oracle checks that PyTorch float32 is within 2e-5 of it on the draw, or refuses the draw: with the
// original draw, BN gammas up to 1.5 closing every residual branch, float32 rounding grew ~14% per bottleneck and
// PyTorch float32 itself missed the bound on ResNet-152); float32 sums over up to ~150 layers in a different
// order than PyTorch's, with BN folded here and not there, drift by a few 1e-6 relative per layer. Gradients: the reference is PyTorch in float64 (the oracle refuses random draws on which
// float32 PyTorch is more than 1e-4 off float64, i.e. ill-conditioned ones with activations at a ReLU kink);
// per tensor max|diff| <= 1e-3 x max(1e-3, max|ref grad|): float32 batch-statistics BN backward through ~20
// layers; any wrong formula or missing term is O(1) of the tensor's scale.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>

#include "engine/autograd.h"
#include "engine/ops.h"
#include "engine/safetensors.h"
#include "layers/batch_norm.h"
#include "layers/dropout.h"
#include "models/backbone.h"
#include "models/state_dict.h"
#include "test_util.h"

namespace omniloc {
namespace {

std::map<std::string, Tensor> read_tensors(const std::string& path) {
  std::map<std::string, Tensor> out;
  for (const auto& [name, raw] : read_safetensors(path).tensors) out[name] = raw.to_float_tensor();
  return out;
}

std::unique_ptr<Backbone> load_reference_weights(const std::string& arch, const std::string& path) {
  auto net = create_backbone(arch, 9);
  load_state_dict_from_safetensors(*net, read_safetensors(path), {.source = path});
  return net;
}

using test::argmax_row;

TEST(BackboneParity, EvalLogitsAndDescriptorsMatchTorchvision) {
  ASSERT_TRUE(test::have_torch());
  const std::string dir = test::temp_dir();
  struct Case {
    std::string arch;
    std::vector<std::array<int, 3>> inputs;
  };
  const std::vector<Case> cases = {
      {"alexnet", {{1, 128, 512}, {2, 224, 224}}},
      {"resnet152", {{1, 128, 512}, {2, 96, 160}}},
      {"resnext101_64x4d", {{1, 128, 512}, {2, 96, 160}}},
      {"mobilenet_v3_large", {{1, 128, 512}, {2, 224, 224}}},
  };
  std::string spec = "{\"models\": [";
  for (size_t i = 0; i < cases.size(); ++i) {
    spec += std::string(i ? "," : "") + "{\"arch\": \"" + cases[i].arch + "\", \"classes\": 9, \"seed\": " +
            std::to_string(11 + i) + ", \"inputs\": [";
    for (size_t j = 0; j < cases[i].inputs.size(); ++j) {
      const auto& s = cases[i].inputs[j];
      spec += std::string(j ? "," : "") + "[" + std::to_string(s[0]) + "," + std::to_string(s[1]) + "," +
              std::to_string(s[2]) + "]";
    }
    spec += "]}";
  }
  spec += "]}";
  std::ofstream(dir + "/spec.json") << spec;
  test::run_python("ref_models.py", {"eval", dir + "/spec.json", dir});

  NoGradGuard no_grad;
  for (size_t i = 0; i < cases.size(); ++i) {
    const std::string tag = dir + "/" + cases[i].arch + "_" + std::to_string(i);
    SCOPED_TRACE(cases[i].arch);
    auto net = load_reference_weights(cases[i].arch, tag + ".weights.safetensors");
    net->eval();
    auto io = read_tensors(tag + ".io.safetensors");
    for (size_t j = 0; j < cases[i].inputs.size(); ++j) {
      SCOPED_TRACE("input " + shape_to_string(io["x" + std::to_string(j)].shape()));
      const BackboneOutput out = net->forward(io["x" + std::to_string(j)]);
      const Tensor& ref_logits = io["logits" + std::to_string(j)];
      const Tensor& ref_desc = io["descriptor" + std::to_string(j)];
      EXPECT_TRUE(test::close_to_scale(out.logits, ref_logits, 1e-4));
      EXPECT_TRUE(test::close_to_scale(out.descriptor, ref_desc, 1e-4));
      EXPECT_EQ(out.descriptor.size(1), net->descriptor_size());
      for (int64_t r = 0; r < ref_logits.size(0); ++r) EXPECT_EQ(argmax_row(out.logits, r), argmax_row(ref_logits, r));
    }
    std::remove((tag + ".weights.safetensors").c_str());  // up to 330 MB each
  }
}

::testing::AssertionResult grad_close(const Tensor& actual, const Tensor& expected, double tol) {
  if (!actual.defined()) return ::testing::AssertionFailure() << "no gradient";
  if (actual.shape() != expected.shape())
    return ::testing::AssertionFailure() << "shape " << shape_to_string(actual.shape()) << " vs "
                                         << shape_to_string(expected.shape());
  const auto a = actual.to_vector(), e = expected.to_vector();
  double scale = 1e-3, worst = 0.0;
  for (float v : e) scale = std::max(scale, static_cast<double>(std::fabs(v)));
  for (size_t k = 0; k < a.size(); ++k) {
    const double d = std::fabs(static_cast<double>(a[k]) - e[k]);
    worst = std::isnan(d) ? 1e300 : std::max(worst, d);
  }
  if (worst <= tol * scale) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "max |diff| " << worst << " exceeds " << tol << " x " << scale;
}

TEST(BackboneParity, TrainingForwardGradientsAndRunningStatsMatchTorchvision) {
  ASSERT_TRUE(test::have_torch());
  const std::string dir = test::temp_dir();
  const std::vector<std::string> archs = {"mobilenet_v3_large", "resnet18"};
  std::ofstream(dir + "/spec.json") << "{\"models\": [{\"arch\": \"mobilenet_v3_large\", \"classes\": 9, \"seed\": 5,"
                                       " \"inputs\": [[2, 64, 96]]}, {\"arch\": \"resnet18\", \"classes\": 9,"
                                       " \"seed\": 7, \"inputs\": [[2, 64, 96]]}]}";
  test::run_python("ref_models.py", {"train", dir + "/spec.json", dir});
  for (size_t i = 0; i < archs.size(); ++i) {
    SCOPED_TRACE(archs[i]);
    const std::string tag = dir + "/" + archs[i] + "_" + std::to_string(i);
    auto net = load_reference_weights(archs[i], tag + ".weights.safetensors");
    auto io = read_tensors(tag + ".io.safetensors");
    for (auto& [name, m] : net->named_modules())
      if (auto* d = dynamic_cast<Dropout*>(m)) d->set_p(0.0f);
    net->train();
    std::vector<int64_t> targets;
    for (float t : io["targets"].to_vector()) targets.push_back(static_cast<int64_t>(t));
    const BackboneOutput out = net->forward(io["x"]);
    Tensor loss = ops::cross_entropy(out.logits, targets);
    EXPECT_TRUE(test::close_to_scale(out.logits, io["logits"], 1e-4));
    EXPECT_TRUE(test::close_to_scale(out.descriptor, io["descriptor"], 1e-4));
    EXPECT_NEAR(loss.item(), io["loss"].item(), 1e-4 * std::max(1.0f, io["loss"].item()));
    loss.backward();
    int checked = 0;
    for (auto& [name, p] : net->named_parameters()) {
      SCOPED_TRACE("grad of " + name);
      auto it = io.find("grad." + name);
      ASSERT_NE(it, io.end());
      EXPECT_TRUE(grad_close(p->grad(), it->second, 1e-3));
      ++checked;
    }
    EXPECT_EQ(checked, static_cast<int>(net->named_parameters().size()));
    for (auto& [name, b] : net->named_buffers()) {
      SCOPED_TRACE("buffer " + name);
      auto it = io.find("after." + name);
      ASSERT_NE(it, io.end());
      // Running stats: one momentum step of batch statistics (unbiased variance), float32: 1e-5 of scale.
      EXPECT_TRUE(test::close_to_scale(*b, it->second, 1e-5));
    }
  }
}

}  // namespace
}  // namespace omniloc
