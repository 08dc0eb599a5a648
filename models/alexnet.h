// AlexNet as torchvision 0.14 builds it (the "one weird trick" variant), member for member:
//
//   features    Sequential: 0 Conv 11x11/4 p2 3->64, 1 ReLU, 2 MaxPool 3/2, 3 Conv 5x5 p2 64->192, 4 ReLU,
//               5 MaxPool 3/2, 6 Conv 3x3 192->384, 7 ReLU, 8 Conv 384->256, 9 ReLU, 10 Conv 256->256,
//               11 ReLU, 12 MaxPool 3/2 (every conv with bias, no norm)
//   avgpool     AdaptiveAvgPool2d(6, 6)            -> descriptor [N, 9216] = flatten(256 x 6 x 6)
//   classifier  0 Dropout(0.5), 1 Linear(9216, 4096), 2 ReLU, 3 Dropout(0.5), 4 Linear(4096, 4096), 5 ReLU,
//               6 Linear(4096, classes)
#pragma once

#include <string>

#include "layers/pooling.h"
#include "layers/sequential.h"
#include "models/backbone.h"

namespace omniloc {

class AlexNet : public Backbone {
 public:
  explicit AlexNet(int num_classes);
  BackboneOutput forward(const Tensor& x) override;
  const std::string& arch() const override { return arch_; }
  int num_classes() const override { return num_classes_; }
  int64_t descriptor_size() const override { return 256 * 6 * 6; }
  // PyTorch's defaults (torchvision's AlexNet has no init of its own): kaiming_uniform(a = sqrt 5).
  void reset_parameters(uint64_t seed) override;
  void reset_classifier(uint64_t seed) override;
  std::string classifier_prefix() const override { return "classifier.6"; }

  Sequential features;
  AdaptiveAvgPool2d avgpool{6, 6};
  Sequential classifier;

 private:
  std::string arch_ = "alexnet";
  int num_classes_;
};

}  // namespace omniloc
