// --int8-linear (kernels::set_linear_int8): the Linear layers on INT8 weights, per-row scales. One network with a
// big classifier (AlexNet: 58 M weights in its three Linear layers) and one with a small one (MobileNetV3-L), random
// weights (torchvision's initialisation) at 3x64x128: the logits stay within cosine 0.999 of FP32 with the same
// top-1 class (issue 7's terms for a lower precision), the descriptors (the pooled features, before any Linear)
// are unchanged bit for bit, and an inference-only model releases the Linear layers' FP32 weights.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "engine/autograd.h"
#include "engine/kernels/linear_int8.h"
#include "engine/random.h"
#include "layers/linear.h"
#include "models/backbone.h"
#include "test_util.h"

namespace omniloc {
namespace {


struct ScopedInt8Linear {
  explicit ScopedInt8Linear(bool on) : was(kernels::linear_int8_enabled()) { kernels::set_linear_int8(on); }
  ~ScopedInt8Linear() { kernels::set_linear_int8(was); }
  bool was;
};

TEST(Int8Linear, LogitsWithinCosine0999OfFp32AndTheWeightsReleased) {
  Rng rng(12);
  const Tensor x = Tensor::uniform({1, 3, 64, 128}, rng, 0.0f, 1.0f);
  for (const std::string arch : {"alexnet", "mobilenet_v3_large"}) {
    SCOPED_TRACE(arch);
    auto net = create_backbone(arch, 9);
    net->reset_parameters(22);
    net->eval();
    NoGradGuard no_grad;
    const BackboneOutput f = net->forward(x);
    BackboneOutput q;
    {
      const ScopedInt8Linear int8(true);
      net->prepare_inference();  // quantises every Linear and drops its FP32 weights
      q = net->forward(x);
    }
    const double cos_logits = test::cosine_similarity(f.logits, q.logits);
    std::printf("%-20s int8 linear, cosine to fp32: logits %.6f\n", arch.c_str(), cos_logits);
    EXPECT_GE(cos_logits, 0.999);
    EXPECT_EQ(test::argmax_row(q.logits, 0), test::argmax_row(f.logits, 0));
    EXPECT_EQ(q.descriptor.to_vector(), f.descriptor.to_vector());
    int linears = 0;
    for (auto& [name, m] : net->named_modules())
      if (auto* l = dynamic_cast<Linear*>(m)) {
        ++linears;
        EXPECT_FALSE(l->weight.has_storage()) << name;
      }
    EXPECT_GT(linears, 0);
    // Still INT8 once the switch is off again: the layer keeps what it was prepared with.
    EXPECT_EQ(net->forward(x).logits.to_vector(), q.logits.to_vector());
  }
}

// The CLI flag: reported by bench --json, accepted by infer-like commands' parsers.
TEST(Int8Linear, BenchReportsTheFlag) {
  for (const bool on : {false, true}) {
    std::vector<std::string> args = {"bench", "--arch", "mobilenet_v3_small", "--height", "64", "--width", "96",
                                     "--threads", "1", "--warmup", "0", "--runs", "1", "--json"};
    if (on) args.push_back("--int8-linear");
    std::string js;
    ASSERT_EQ(test::run_omniloc(args, &js), 0) << js;
    EXPECT_EQ(nlohmann::json::parse(js)["int8_linear"].get<bool>(), on);
  }
}

}  // namespace
}  // namespace omniloc
