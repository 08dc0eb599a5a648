// Memory-lean Winograd (`--winograd lean`, engine/kernels/conv2d.h set_conv_winograd_lean): the same network
// and input packed with U held and with U made at each forward, the outputs compared. The kernels' own tests
// (tests/engine/test_conv2d_winograd.cpp) show F(2x2, 3x3) gives the same bits either way; here the networks
// also hold F(4x4) and F(2x2, 5x5) layers, whose U the lean path rounds in float where the packing rounds a
// double U once, and ResNet-50's 512-channel 3x3s, which lean mode runs on the im2col GEMM: so the bound is
// relative, 1e-5 of the largest |logit| (the backbones' parity tests against torchvision allow 1e-4), and the
// top class must agree. After prepare_inference (plain weights released) the lean network gives the same bits.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "engine/autograd.h"
#include "engine/kernels/conv2d.h"
#include "engine/random.h"
#include "models/backbone.h"
#include "test_util.h"

namespace omniloc {
namespace {

double max_abs(const Tensor& t) {
  const Tensor c = t.contiguous();
  double m = 0;
  for (int64_t i = 0; i < c.numel(); ++i) m = std::max(m, std::abs(double(c.data()[i])));
  return m;
}
double max_abs_diff(const Tensor& a, const Tensor& b) {
  const Tensor ac = a.contiguous(), bc = b.contiguous();
  double m = 0;
  for (int64_t i = 0; i < ac.numel(); ++i) m = std::max(m, std::abs(double(ac.data()[i]) - bc.data()[i]));
  return m;
}

BackboneOutput run(Backbone& net, bool lean, const Tensor& x) {
  const bool previous = kernels::conv_winograd_lean();
  kernels::set_conv_winograd_lean(lean);
  net.weights_changed();  // drops the packed weights: the next forward packs them in this mode
  NoGradGuard no_grad;
  BackboneOutput out = net.forward(x);
  kernels::set_conv_winograd_lean(previous);
  return out;
}

TEST(WinogradLean, NetworksGiveThePackedOutputs) {
  Rng rng(9);
  const Tensor x = Tensor::uniform({1, 3, 64, 128}, rng, 0.0f, 1.0f);
  for (const std::string arch : {"alexnet", "resnet50"}) {
    SCOPED_TRACE(arch);
    auto net = create_backbone(arch, 9);
    net->reset_parameters(22);
    net->eval();
    const BackboneOutput packed = run(*net, false, x);
    const BackboneOutput lean = run(*net, true, x);
    const double scale = max_abs(packed.logits), d = max_abs_diff(packed.logits, lean.logits);
    const double dd = max_abs_diff(packed.descriptor, lean.descriptor), ds = max_abs(packed.descriptor);
    std::printf("%-10s lean - packed: max |dlogit| %.3g of %.3g, max |ddescriptor| %.3g of %.3g\n", arch.c_str(), d,
                scale, dd, ds);
    EXPECT_GT(scale, 0.0);
    EXPECT_LE(d, 1e-5 * scale);
    EXPECT_LE(dd, 1e-5 * ds);
    EXPECT_EQ(test::argmax_row(lean.logits, 0), test::argmax_row(packed.logits, 0));

    // Prepared for inference in lean mode: the plain weights the sources replace are released, same bits.
    kernels::set_conv_winograd_lean(true);
    net->prepare_inference();
    kernels::set_conv_winograd_lean(false);  // the packing is done: the mode no longer matters
    NoGradGuard no_grad;
    const BackboneOutput prepared = net->forward(x);
    EXPECT_EQ(max_abs_diff(prepared.logits, lean.logits), 0.0);
    EXPECT_EQ(max_abs_diff(prepared.descriptor, lean.descriptor), 0.0);
  }
}

}  // namespace
}  // namespace omniloc
