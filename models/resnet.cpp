#include "models/resnet.h"

#include <stdexcept>

#include "engine/ops.h"
#include "layers/activation.h"
#include "layers/init.h"
#include "models/families.h"

namespace omniloc {

namespace {

Conv2dConfig conv3x3(int64_t in, int64_t out, int stride, int groups = 1) {
  return Conv2dConfig{.in_channels = in, .out_channels = out, .kernel_h = 3, .kernel_w = 3, .stride = stride,
                      .padding = 1, .groups = groups, .bias = false};
}
Conv2dConfig conv1x1(int64_t in, int64_t out) {
  return Conv2dConfig{.in_channels = in, .out_channels = out, .padding = 0, .bias = false};
}

// downsample = [conv1x1 stride s, BN] when the identity does not fit the block's output, else null.
std::unique_ptr<Conv2dNormActivation> make_downsample(int64_t in, int64_t out, int stride) {
  if (stride == 1 && in == out) return nullptr;
  return std::make_unique<Conv2dNormActivation>(ConvNormActConfig{.in_channels = in, .out_channels = out,
                                                                  .kernel = 1, .stride = stride, .padding = 0,
                                                                  .activation = Activation::None});
}

}  // namespace

// ---- spec --------------------------------------------------------------------------------------------------

ResNetSpec resnet_spec(const std::string& arch) {
  if (arch == "resnet18") return {arch, false, {2, 2, 2, 2}, 1, 64};
  if (arch == "resnet34") return {arch, false, {3, 4, 6, 3}, 1, 64};
  if (arch == "resnet50") return {arch, true, {3, 4, 6, 3}, 1, 64};
  if (arch == "resnet101") return {arch, true, {3, 4, 23, 3}, 1, 64};
  if (arch == "resnet152") return {arch, true, {3, 8, 36, 3}, 1, 64};
  if (arch == "resnext50_32x4d") return {arch, true, {3, 4, 6, 3}, 32, 4};
  if (arch == "resnext101_32x8d") return {arch, true, {3, 4, 23, 3}, 32, 8};
  if (arch == "resnext101_64x4d") return {arch, true, {3, 4, 23, 3}, 64, 4};
  if (arch == "wide_resnet50_2") return {arch, true, {3, 4, 6, 3}, 1, 128};
  if (arch == "wide_resnet101_2") return {arch, true, {3, 4, 23, 3}, 1, 128};
  throw std::invalid_argument("resnet_spec: unknown architecture '" + arch + "'");
}

// ---- BasicBlock ----------------------------------------------------------------------------------------------

BasicBlock::BasicBlock(const ResidualBlockConfig& c)
    : conv1(conv3x3(c.in_channels, c.planes, c.stride)),
      bn1(c.planes),
      conv2(conv3x3(c.planes, c.planes, 1)),
      bn2(c.planes),
      downsample(make_downsample(c.in_channels, c.planes * kExpansion, c.stride)) {
  if (c.groups != 1 || c.width_per_group != 64)
    throw std::invalid_argument("BasicBlock only supports groups=1 and width_per_group=64");
  register_module("conv1", conv1);
  register_module("bn1", bn1);
  register_module("conv2", conv2);
  register_module("bn2", bn2);
  if (downsample) register_module("downsample", *downsample);
}

void BasicBlock::on_mode_change() {
  fold1_.invalidate();
  fold2_.invalidate();
}

void BasicBlock::on_prepare_inference() {
  fold1_.prepare_inference(conv1, bn1);
  fold2_.prepare_inference(conv2, bn2);
}

Tensor BasicBlock::forward(const Tensor& x) {
  Tensor y = fold1_.forward_relu(x, conv1, bn1, *this);
  const Tensor identity = downsample ? downsample->forward(x) : x;
  return fold2_.forward_add_relu(y, conv2, bn2, identity, *this);
}

// ---- Bottleneck ----------------------------------------------------------------------------------------------

namespace {
int64_t bottleneck_width(const ResidualBlockConfig& c) {
  return c.planes * c.width_per_group / 64 * c.groups;
}
}  // namespace

Bottleneck::Bottleneck(const ResidualBlockConfig& c)
    : conv1(conv1x1(c.in_channels, bottleneck_width(c))),
      bn1(bottleneck_width(c)),
      conv2(conv3x3(bottleneck_width(c), bottleneck_width(c), c.stride, c.groups)),
      bn2(bottleneck_width(c)),
      conv3(conv1x1(bottleneck_width(c), c.planes * kExpansion)),
      bn3(c.planes * kExpansion),
      downsample(make_downsample(c.in_channels, c.planes * kExpansion, c.stride)) {
  register_module("conv1", conv1);
  register_module("bn1", bn1);
  register_module("conv2", conv2);
  register_module("bn2", bn2);
  register_module("conv3", conv3);
  register_module("bn3", bn3);
  if (downsample) register_module("downsample", *downsample);
}

void Bottleneck::on_mode_change() {
  fold1_.invalidate();
  fold2_.invalidate();
  fold3_.invalidate();
}

void Bottleneck::on_prepare_inference() {
  fold1_.prepare_inference(conv1, bn1);
  fold2_.prepare_inference(conv2, bn2);
  fold3_.prepare_inference(conv3, bn3);
}

Tensor Bottleneck::forward(const Tensor& x) {
  Tensor y = fold1_.forward_relu(x, conv1, bn1, *this);
  y = fold2_.forward_relu(y, conv2, bn2, *this);
  const Tensor identity = downsample ? downsample->forward(x) : x;
  return fold3_.forward_add_relu(y, conv3, bn3, identity, *this);
}

// ---- ResNet --------------------------------------------------------------------------------------------------

ResNet::ResNet(const ResNetSpec& spec, int num_classes)
    : conv1(Conv2dConfig{.in_channels = 3, .out_channels = 64, .kernel_h = 7, .kernel_w = 7, .stride = 2,
                         .padding = 3, .bias = false}),
      bn1(64),
      fc(512 * (spec.bottleneck ? Bottleneck::kExpansion : BasicBlock::kExpansion), num_classes),
      spec_(spec),
      num_classes_(num_classes) {
  if (num_classes <= 0) throw std::invalid_argument(spec.arch + ": num_classes must be positive");
  if (spec.blocks.size() != 4) throw std::invalid_argument(spec.arch + ": a ResNet has four stages");
  register_module("conv1", conv1);
  register_module("bn1", bn1);
  register_module("maxpool", maxpool);
  Sequential* stages[4] = {&layer1, &layer2, &layer3, &layer4};
  const int expansion = spec.bottleneck ? Bottleneck::kExpansion : BasicBlock::kExpansion;
  int64_t in = 64;
  for (int s = 0; s < 4; ++s) {
    const int64_t planes = int64_t{64} << s;
    for (int b = 0; b < spec.blocks[s]; ++b) {
      ResidualBlockConfig c{.in_channels = in, .planes = planes, .stride = (b == 0 && s > 0) ? 2 : 1,
                            .groups = spec.groups, .width_per_group = spec.width_per_group};
      if (spec.bottleneck)
        stages[s]->add<Bottleneck>(c);
      else
        stages[s]->add<BasicBlock>(c);
      in = planes * expansion;
    }
    register_module("layer" + std::to_string(s + 1), *stages[s]);
  }
  register_module("avgpool", avgpool);
  register_module("fc", fc);
  reset_parameters(0);
}

BackboneOutput ResNet::forward(const Tensor& x) {
  if (x.dim() != 4 || x.size(1) != 3)
    throw std::invalid_argument(spec_.arch + ": input of shape " + shape_to_string(x.shape()) +
                                ", expected [N, 3, H, W]");
  Tensor y = stem_fold_.forward_relu(x, conv1, bn1, *this);
  y = maxpool.forward(y);
  y = layer4.forward(layer3.forward(layer2.forward(layer1.forward(y))));
  BackboneOutput out;
  out.descriptor = ops::flatten(avgpool.forward(y), 1);
  out.logits = fc.forward(out.descriptor);
  return out;
}

void ResNet::reset_parameters(uint64_t seed) {
  Rng rng(seed);
  for (auto& [name, m] : named_modules()) {
    if (auto* c = dynamic_cast<Conv2d*>(m)) init::kaiming_normal_fan_out_(c->weight, rng);
    if (auto* bn = dynamic_cast<BatchNorm2d*>(m)) bn->reset_default();
  }
  fc.reset_default(rng);
  weights_changed();
}

void ResNet::reset_classifier(uint64_t seed) {
  Rng rng(seed);
  fc.reset_default(rng);
  weights_changed();
}

std::unique_ptr<Backbone> make_resnet(const std::string& arch, int num_classes) {
  return std::make_unique<ResNet>(resnet_spec(arch), num_classes);
}

}  // namespace omniloc
