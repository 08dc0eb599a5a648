#include "models/alexnet.h"

#include <stdexcept>

#include "engine/ops.h"
#include "layers/activation.h"
#include "layers/conv2d.h"
#include "layers/dropout.h"
#include "layers/linear.h"
#include "models/families.h"

namespace omniloc {

namespace {
Conv2dConfig conv(int64_t in, int64_t out, int k, int stride, int pad) {
  return Conv2dConfig{.in_channels = in, .out_channels = out, .kernel_h = k, .kernel_w = k, .stride = stride,
                      .padding = pad, .bias = true};
}
}  // namespace

AlexNet::AlexNet(int num_classes) : num_classes_(num_classes) {
  if (num_classes <= 0) throw std::invalid_argument("alexnet: num_classes must be positive");
  features.add<Conv2d>(conv(3, 64, 11, 4, 2));
  features.add<ActivationLayer>(Activation::ReLU);
  features.add<MaxPool2d>(3, 2);
  features.add<Conv2d>(conv(64, 192, 5, 1, 2));
  features.add<ActivationLayer>(Activation::ReLU);
  features.add<MaxPool2d>(3, 2);
  features.add<Conv2d>(conv(192, 384, 3, 1, 1));
  features.add<ActivationLayer>(Activation::ReLU);
  features.add<Conv2d>(conv(384, 256, 3, 1, 1));
  features.add<ActivationLayer>(Activation::ReLU);
  features.add<Conv2d>(conv(256, 256, 3, 1, 1));
  features.add<ActivationLayer>(Activation::ReLU);
  features.add<MaxPool2d>(3, 2);
  classifier.add<Dropout>(0.5f, random());
  classifier.add<Linear>(256 * 6 * 6, 4096);
  classifier.add<ActivationLayer>(Activation::ReLU);
  classifier.add<Dropout>(0.5f, random());
  classifier.add<Linear>(4096, 4096);
  classifier.add<ActivationLayer>(Activation::ReLU);
  classifier.add<Linear>(4096, num_classes);
  register_module("features", features);
  register_module("avgpool", avgpool);
  register_module("classifier", classifier);
  reset_parameters(0);
}

BackboneOutput AlexNet::forward(const Tensor& x) {
  if (x.dim() != 4 || x.size(1) != 3)
    throw std::invalid_argument("alexnet: input of shape " + shape_to_string(x.shape()) + ", expected [N, 3, H, W]");
  // features.forward(x), but in inference each Conv2d's ReLU runs in the convolution's store (the ReLU modules
  // stay where torchvision has them, features.1 ... 11; they just have nothing left to do).
  Tensor y = x;
  for (size_t i = 0; i < features.size(); ++i) {
    auto* conv = dynamic_cast<Conv2d*>(&features[i]);
    auto* relu = i + 1 < features.size() ? dynamic_cast<ActivationLayer*>(&features[i + 1]) : nullptr;
    if (conv && relu && relu->kind() == Activation::ReLU) {
      Tensor fused = conv->forward_fused_activation(y, kernels::ConvActivation::Relu);
      if (fused.defined()) {
        y = std::move(fused);
        ++i;
        continue;
      }
    }
    y = features[i].forward(y);
  }
  BackboneOutput out;
  out.descriptor = ops::flatten(avgpool.forward(y), 1);
  out.logits = classifier.forward(out.descriptor);
  return out;
}

void AlexNet::reset_parameters(uint64_t seed) {
  Rng rng(seed);
  for (auto& [name, m] : named_modules()) {
    if (auto* c = dynamic_cast<Conv2d*>(m)) c->reset_default(rng);
    if (auto* l = dynamic_cast<Linear*>(m)) l->reset_default(rng);
  }
  weights_changed();
}

void AlexNet::reset_classifier(uint64_t seed) {
  Rng rng(seed);
  classifier.get<Linear>(6).reset_default(rng);
  weights_changed();
}

std::unique_ptr<Backbone> make_alexnet(const std::string& arch, int num_classes) {
  if (arch != "alexnet") throw std::invalid_argument("make_alexnet: unknown architecture '" + arch + "'");
  return std::make_unique<AlexNet>(num_classes);
}

}  // namespace omniloc
