// omniloc's training step against PyTorch: from the same initial weights and batch order, 20 SGD-momentum
// steps give the same losses within 1e-3 relative (the bound: float32 reductions in another order,
// amplified through 20 steps of BatchNorm in train mode). The reference losses are PyTorch's float64 run; the
// oracle refuses a setup where PyTorch float32 is more than 2e-4 off it at any step (chaotic: then no float32
// engine can be held to 1e-3). ResNet-18 (batch 8, 96x128) uses torchvision's zero_init_residual=True: with the
// default init PyTorch float32 vs float64 already differ by 1.9e-3 at step 6 and 3e-2 at step 18 (that drift,
// not a bug, was why omniloc missed after step 4); with it they agree to 2.5e-5 over the 20 steps.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "engine/ops.h"
#include "engine/optim.h"
#include "engine/safetensors.h"
#include "layers/dropout.h"
#include "models/backbone.h"
#include "models/state_dict.h"
#include "test_util.h"

namespace omniloc {
namespace {

// The oracle runs with dropout p = 0 (the libraries' random streams differ): ours is switched off the same way.
void disable_dropout(Backbone& net) {
  for (auto& [name, m] : net.named_modules())
    if (auto* d = dynamic_cast<Dropout*>(m)) d->set_p(0.0f);
}

class TrainingParity : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(OMNILOC_TEST_TMP "/training_parity");
    std::filesystem::create_directories(*dir_);
    test::run_python("ref_training.py", {*dir_, "mobilenet_v3_large:4:64x96", "resnet18:8:96x128"});
  }
  static void TearDownTestSuite() { delete dir_; }

  void check(const std::string& arch, int64_t batch_size, int64_t h, int64_t w) {
    auto net = create_backbone(arch, 4);
    const SafetensorsFile init = read_safetensors(*dir_ + "/" + arch + "_init.safetensors");
    load_state_dict_from_safetensors(*net, init, {.source = arch + "_init"});
    const SafetensorsFile data = read_safetensors(*dir_ + "/" + arch + "_data.safetensors");
    const Tensor x = data.find("x")->to_float_tensor();
    const Tensor y = data.find("y")->to_float_tensor();
    const Tensor order = data.find("order")->to_float_tensor();
    const Tensor losses = data.find("losses")->to_float_tensor();
    net->train();
    disable_dropout(*net);
    Sgd sgd(net->parameters(), {.lr = 1e-3f, .momentum = 0.9f});
    const int64_t plane = 3 * h * w;
    for (int step = 0; step < 20; ++step) {
      Tensor batch = Tensor::empty({batch_size, 3, h, w});
      std::vector<int64_t> labels;
      for (int64_t i = 0; i < batch_size; ++i) {
        const int64_t idx = static_cast<int64_t>(order.at({step, i}));
        std::copy(x.data() + idx * plane, x.data() + (idx + 1) * plane, batch.data() + i * plane);
        labels.push_back(static_cast<int64_t>(y.at({idx})));
      }
      sgd.zero_grad();
      Tensor loss = ops::cross_entropy(net->forward(batch).logits, labels);
      const double got = loss.item(), want = losses.at({step});
      EXPECT_NEAR(got, want, 1e-3 * std::fabs(want)) << arch << " step " << step;
      loss.backward();
      sgd.step();
    }
  }

  static std::string* dir_;
};

std::string* TrainingParity::dir_ = nullptr;

TEST_F(TrainingParity, MobileNetV3LargeLossesMatchPyTorchOver20Steps) { check("mobilenet_v3_large", 4, 64, 96); }
TEST_F(TrainingParity, ResNet18LossesMatchPyTorchOver20Steps) { check("resnet18", 8, 96, 128); }

}  // namespace
}  // namespace omniloc
