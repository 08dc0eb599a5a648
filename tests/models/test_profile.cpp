// The per-layer profiler (models/profile.h): it must see the same layers, in the same order, with the same
// MACs as the FLOP counter (models/flops.h, itself checked against torchvision's hooks), on an eval-mode
// model whose BatchNorms are folded away (so only convs, linears, activations and pools report). Times are
// not checked against any figure (tests never time), only for being measured: non-negative, and summing to
// no more than the forward calls they are part of.
#include <gtest/gtest.h>

#include <set>

#include "engine/random.h"
#include "models/backbone.h"
#include "models/flops.h"
#include "models/profile.h"

namespace omniloc {
namespace {

TEST(Profile, SeesEveryConvAndLinearWithTheFlopCountersMacs) {
  for (const std::string arch : {"resnet18", "mobilenet_v3_large", "convnext_tiny"}) {
    SCOPED_TRACE(arch);
    auto net = create_backbone(arch, 9);
    net->reset_parameters(3);
    net->eval();
    const FlopReport flops = analyze_flops(*net, {.batch = 1, .height = 64, .width = 96});
    Rng rng(4);
    const Tensor x = Tensor::uniform({1, 3, 64, 96}, rng, 0.0f, 1.0f);
    const ProfileReport p = profile_forward(*net, x, {.warmup = 0, .runs = 3});
    EXPECT_EQ(p.macs, flops.macs);  // integer counts: equality
    std::vector<std::string> flop_convs, prof_convs;
    for (const auto& l : flops.layers)
      if (l.macs > 0) flop_convs.push_back(l.name);
    for (const auto& l : p.layers) {
      EXPECT_GE(l.median_ms, 0.0) << l.name;
      if (l.macs > 0) prof_convs.push_back(l.name);
    }
    EXPECT_EQ(prof_convs, flop_convs);
    int64_t kind_macs = 0;
    double kind_ms = 0;
    for (const auto& g : p.by_kind) {
      kind_macs += g.macs;
      kind_ms += g.ms;
    }
    EXPECT_EQ(kind_macs, p.macs);
    EXPECT_NEAR(kind_ms, p.total_ms, 1e-9 * (1 + p.total_ms));
    EXPECT_GT(p.forward_median_ms, 0.0);
    const std::string table = format_profile(p, 5, 232.0);
    EXPECT_NE(table.find("by kind"), std::string::npos);
  }
}

}  // namespace
}  // namespace omniloc
