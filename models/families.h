// One factory per backbone family; models/registry.cpp maps every torchvision name to one of them.
//
// To "models2": make_efficientnet_v2 and make_convnext are yours (models/efficientnet*.cpp,
// models/convnext*.cpp): implement them with exactly these signatures. registry.cpp calls them for
// efficientnet_v2_s/m/l and convnext_tiny/small/base/large. Until your definitions land, the registry is
// built without those names (OMNILOC_HAVE_* switches in models/registry.cpp; "models" flips them).
#pragma once

#include <memory>
#include <string>

#include "models/backbone.h"

namespace omniloc {

// "alexnet" (models/alexnet.cpp)
std::unique_ptr<Backbone> make_alexnet(const std::string& arch, int num_classes);
// "resnet18/34/50/101/152", "resnext50_32x4d", "resnext101_64x4d" (models/resnet.cpp)
std::unique_ptr<Backbone> make_resnet(const std::string& arch, int num_classes);
// "mobilenet_v3_large", "mobilenet_v3_small" (models/mobilenet_v3.cpp)
std::unique_ptr<Backbone> make_mobilenet_v3(const std::string& arch, int num_classes);
// "efficientnet_v2_s/m/l" (models2: models/efficientnet*.cpp)
std::unique_ptr<Backbone> make_efficientnet_v2(const std::string& arch, int num_classes);
// "convnext_tiny/small/base/large" (models2: models/convnext*.cpp)
std::unique_ptr<Backbone> make_convnext(const std::string& arch, int num_classes);

}  // namespace omniloc
