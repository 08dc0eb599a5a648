// The six backbones of the paper (and their smaller siblings), built by torchvision name.
//
//   auto net = create_backbone("mobilenet_v3_large", /*num_classes=*/9);
//   net->load_state_dict(weights);          // torchvision's state_dict keys, unchanged
//   net->eval();
//   BackboneOutput out = net->forward(x);   // x [N, 3, H, W], RGB in [0, 1]
//   out.logits      // [N, num_classes]
//   out.descriptor  // [N, D]: the flattened global-average-pool output (AlexNet 9216, ResNet-152 2048, ...)
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "engine/random.h"
#include "engine/tensor.h"
#include "layers/module.h"

namespace omniloc {

struct BackboneOutput {
  Tensor logits;
  Tensor descriptor;
};

class Backbone : public Module {
 public:
  virtual BackboneOutput forward(const Tensor& x) = 0;
  virtual const std::string& arch() const = 0;
  virtual int num_classes() const = 0;
  virtual int64_t descriptor_size() const = 0;
  // Re-initialises every parameter as torchvision does for this architecture (seeded).
  virtual void reset_parameters(uint64_t seed) = 0;
  // Re-initialises only the last classifier layer (classifier.6 / fc / classifier.3 / ...), seeded.
  virtual void reset_classifier(uint64_t seed) = 0;
  // The state_dict prefix of the last classifier layer, e.g. "fc" or "classifier.3".
  virtual std::string classifier_prefix() const = 0;

  // The one random stream of the network's Dropout and StochasticDepth layers in training mode: layers draw
  // from random(), and the trainer reseeds it every epoch, so training is deterministic for a seed.
  Rng& random() { return rng_; }
  void set_random_seed(uint64_t seed) { rng_.seed_with(seed); }

 private:
  Rng rng_{0x0d0e};
};

struct BackboneInfo {
  std::string name;         // torchvision's name, e.g. "resnext101_64x4d"
  std::string family;       // "alexnet", "resnet", "mobilenet_v3", "efficientnet_v2", "convnext"
  bool in_paper = false;    // one of the six
  int64_t descriptor_size = 0;
};

std::vector<BackboneInfo> backbone_registry();
// Throws std::invalid_argument listing the known names when `arch` is unknown.
std::unique_ptr<Backbone> create_backbone(const std::string& arch, int num_classes = 9);

}  // namespace omniloc
