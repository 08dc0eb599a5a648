// The one table of architectures: torchvision name -> family, in-paper mark, descriptor size, factory.
#include <functional>
#include <stdexcept>

#include "models/backbone.h"
#include "models/families.h"

namespace omniloc {

namespace {

struct Entry {
  BackboneInfo info;
  std::function<std::unique_ptr<Backbone>(const std::string&, int)> make;
};

const std::vector<Entry>& entries() {
  static const std::vector<Entry> table = {
      {{"alexnet", "alexnet", true, 9216}, make_alexnet},
      {{"resnet18", "resnet", false, 512}, make_resnet},
      {{"resnet34", "resnet", false, 512}, make_resnet},
      {{"resnet50", "resnet", false, 2048}, make_resnet},
      {{"resnet101", "resnet", false, 2048}, make_resnet},
      {{"resnet152", "resnet", true, 2048}, make_resnet},
      {{"resnext50_32x4d", "resnet", false, 2048}, make_resnet},
      {{"resnext101_32x8d", "resnet", false, 2048}, make_resnet},
      {{"resnext101_64x4d", "resnet", true, 2048}, make_resnet},
      {{"wide_resnet50_2", "resnet", false, 2048}, make_resnet},
      {{"wide_resnet101_2", "resnet", false, 2048}, make_resnet},
      {{"mobilenet_v3_small", "mobilenet_v3", false, 576}, make_mobilenet_v3},
      {{"mobilenet_v3_large", "mobilenet_v3", true, 960}, make_mobilenet_v3},
      {{"efficientnet_v2_s", "efficientnet_v2", false, 1280}, make_efficientnet_v2},
      {{"efficientnet_v2_m", "efficientnet_v2", false, 1280}, make_efficientnet_v2},
      {{"efficientnet_v2_l", "efficientnet_v2", true, 1280}, make_efficientnet_v2},
      {{"convnext_tiny", "convnext", false, 768}, make_convnext},
      {{"convnext_small", "convnext", false, 768}, make_convnext},
      {{"convnext_base", "convnext", false, 1024}, make_convnext},
      {{"convnext_large", "convnext", true, 1536}, make_convnext},
  };
  return table;
}

}  // namespace

std::vector<BackboneInfo> backbone_registry() {
  std::vector<BackboneInfo> out;
  for (const auto& e : entries()) out.push_back(e.info);
  return out;
}

std::unique_ptr<Backbone> create_backbone(const std::string& arch, int num_classes) {
  for (const auto& e : entries()) {
    if (e.info.name != arch) continue;
    if (num_classes <= 0)
      throw std::invalid_argument(arch + ": num_classes must be positive, got " + std::to_string(num_classes));
    auto net = e.make(arch, num_classes);
    if (net->descriptor_size() != e.info.descriptor_size)
      throw std::logic_error("registry: " + arch + " builds a descriptor of " +
                             std::to_string(net->descriptor_size()) + ", the table says " +
                             std::to_string(e.info.descriptor_size));
    return net;
  }
  std::string known;
  for (const auto& e : entries()) known += (known.empty() ? "" : ", ") + e.info.name;
  throw std::invalid_argument("unknown architecture '" + arch + "'; known: " + known);
}

}  // namespace omniloc
