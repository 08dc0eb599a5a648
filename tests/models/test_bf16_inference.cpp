// BF16 inference (--precision bf16, engine/kernels/gemm_bf16.h): the same weights packed in FP32 and in BF16,
// the same input, and the outputs compared as issue 7 asks: cosine similarity of the logits and of the
// descriptors to FP32 at least 0.999, and the same top-1 class. One network of each family, with every layer
// type of the paper's six (AlexNet itself, MobileNetV3-L itself, and ResNet-50 / ResNeXt-50 / EfficientNetV2-S /
// ConvNeXt-T for their big siblings, whose initialisation alone takes tens of seconds); random weights
// (torchvision's initialisation) at 3x64x128. docs/performance.md has the six themselves and the trained
// synthetic-building model. The GEMM-based convolutions (Winograd F(2x2, 3x3) included) and the linear layers
// are rounded; the direct kernels (depthwise, ResNeXt's grouped, MobileNetV3's fused blocks) and AlexNet's 5x5
// Winograd F(2x2, 5x5) stay FP32.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <sstream>
#include <string>
#include <vector>

#include "engine/autograd.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/random.h"
#include "models/backbone.h"
#include "test_util.h"

namespace omniloc {
namespace {


// The first eval-mode call packs every layer in the precision set then; weights_changed() drops the packed
// panels, so the same network (initialised once: the big four take seconds) packs again in the other precision.
BackboneOutput run(Backbone& net, kernels::Precision precision, const Tensor& x) {
  kernels::ScopedPackingPrecision scoped(precision);
  net.weights_changed();
  NoGradGuard no_grad;
  return net.forward(x);
}

// OMNILOC_BF16_ARCHS=resnet152,efficientnet_v2_l,... runs these instead (the figures docs/performance.md gives
// for the paper's six and the big four come from it); unset, one network of each family.
std::vector<std::string> archs() {
  const char* env = std::getenv("OMNILOC_BF16_ARCHS");
  if (!env || !*env)
    return {"alexnet", "resnet50", "resnext50_32x4d", "mobilenet_v3_large", "efficientnet_v2_s", "convnext_tiny"};
  std::vector<std::string> out;
  std::stringstream list(env);
  for (std::string a; std::getline(list, a, ',');)
    if (!a.empty()) out.push_back(a);
  return out;
}

TEST(Bf16Inference, OneOfEachFamilyStaysWithinCosine0999OfFp32) {
  Rng rng(8);
  const Tensor x = Tensor::uniform({1, 3, 64, 128}, rng, 0.0f, 1.0f);
  for (const std::string& arch : archs()) {
    SCOPED_TRACE(arch);
    auto net = create_backbone(arch, 9);
    net->reset_parameters(21);
    net->eval();
    const BackboneOutput f = run(*net, kernels::Precision::Fp32, x);
    const BackboneOutput h = run(*net, kernels::Precision::Bf16, x);
    const double cos_logits = test::cosine_similarity(f.logits, h.logits),
                 cos_desc = test::cosine_similarity(f.descriptor, h.descriptor);
    std::printf("%-20s cosine to fp32: logits %.6f, descriptor %.6f\n", arch.c_str(), cos_logits, cos_desc);
    EXPECT_GE(cos_logits, 0.999);
    EXPECT_GE(cos_desc, 0.999);
    EXPECT_EQ(test::argmax_row(h.logits, 0), test::argmax_row(f.logits, 0));
  }
}

}  // namespace
}  // namespace omniloc
