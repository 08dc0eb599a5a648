// engine/optim: Sgd against torch.optim.SGD on a fixed quadratic, loss = sum(c p^2 + d p), one and ten steps,
// for plain SGD, momentum 0.9, dampening + weight decay, and nesterov + weight decay; plus checkpoint / resume.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "common/test_util.h"
#include "engine/ops.h"
#include "engine/optim.h"
#include "engine/random.h"
#include "engine/safetensors.h"

namespace omniloc {
namespace {

struct Quadratic {
  Tensor c, d;
  Tensor loss(const Tensor& p) const { return ops::sum(ops::add(ops::mul(ops::mul(c, p), p), ops::mul(d, p))); }
};

Quadratic make_quadratic(Rng& rng, const Shape& shape) {
  return {Tensor::uniform(shape, rng, 0.1f, 1.0f), Tensor::uniform(shape, rng, -1.0f, 1.0f)};
}

void run_steps(Sgd& sgd, const Quadratic& q, int steps) {
  for (int i = 0; i < steps; ++i) {
    sgd.zero_grad();
    q.loss(sgd.parameters()[0]).backward();
    sgd.step();
  }
}

TEST(Sgd, MatchesTorchOptimSgdForOneAndTenSteps) {
  ASSERT_TRUE(test::have_torch());
  Rng rng(5);
  const Shape shape{7, 13};
  const Quadratic q = make_quadratic(rng, shape);
  const Tensor p0 = Tensor::uniform(shape, rng, -2.0f, 2.0f);
  const std::vector<SgdOptions> configs = {
      {.lr = 0.1f},
      {.lr = 0.05f, .momentum = 0.9f},
      {.lr = 0.05f, .momentum = 0.9f, .dampening = 0.1f, .weight_decay = 5e-3f},
      {.lr = 0.05f, .momentum = 0.9f, .weight_decay = 1e-2f, .nesterov = true}};
  nlohmann::json js = nlohmann::json::array();
  for (const auto& o : configs)
    js.push_back({{"lr", o.lr}, {"momentum", o.momentum}, {"dampening", o.dampening},
                  {"weight_decay", o.weight_decay}, {"nesterov", o.nesterov}});
  const std::string dir = test::temp_dir();
  SafetensorsFile in;
  in.metadata["configs"] = js.dump();
  in.tensors = {{"p0", RawTensor::from_tensor(p0)}, {"c", RawTensor::from_tensor(q.c)}, {"d", RawTensor::from_tensor(q.d)}};
  write_safetensors(dir + "/in.safetensors", in);
  test::run_python("ref_sgd.py", {dir + "/in.safetensors", dir + "/out.safetensors"});
  const SafetensorsFile out = read_safetensors(dir + "/out.safetensors");
  auto want = [&](const std::string& k) {
    const RawTensor* r = out.find(k);
    if (!r) throw std::runtime_error("oracle gave no " + k);
    return r->to_float_tensor();
  };
  for (size_t k = 0; k < configs.size(); ++k) {
    const std::string key = std::to_string(k);
    Tensor p = p0.clone().set_requires_grad(true);
    Sgd sgd({p}, configs[k]);
    run_steps(sgd, q, 1);
    // Both sides do the same float32 operations; only the summation order of the (unused) loss differs.
    // 1e-6 relative + 1e-7 absolute after ten steps.
    EXPECT_TRUE(test::all_close(p, want(key + ".step1"), 1e-7, 1e-6)) << "config " << k << " step 1";
    run_steps(sgd, q, 9);
    EXPECT_TRUE(test::all_close(p, want(key + ".step10"), 1e-7, 1e-6)) << "config " << k << " step 10";
    EXPECT_EQ(sgd.step_count(), 10);
    if (configs[k].momentum != 0.0f) {
      // The buffer is a running sum of O(1) gradients whose float rounding depends on how each side orders
      // d(c p p)/dp = c p + c p: 1e-6 absolute (a few ulp of the gradient scale) where entries cancel to ~0.1.
      EXPECT_TRUE(test::all_close(sgd.momentum_buffers()[0], want(key + ".buf10"), 1e-6, 1e-6)) << "config " << k;
    } else {
      EXPECT_FALSE(sgd.momentum_buffers()[0].defined());
    }
  }
}

TEST(Sgd, ResumingFromSavedStateContinuesBitForBit) {
  Rng rng(8);
  const Quadratic q = make_quadratic(rng, {33});
  const Tensor p0 = Tensor::uniform({33}, rng, -2.0f, 2.0f);
  const SgdOptions options{.lr = 0.05f, .momentum = 0.9f, .weight_decay = 1e-3f, .nesterov = true};

  Tensor straight = p0.clone().set_requires_grad(true);
  Sgd a({straight}, options);
  run_steps(a, q, 10);

  Tensor first = p0.clone().set_requires_grad(true);
  Sgd b({first}, options);
  run_steps(b, q, 5);
  // "Checkpoint": copy the parameter, the momentum buffer and the step count into a fresh optimiser.
  Tensor resumed = first.detach().clone().set_requires_grad(true);
  Sgd c({resumed}, options);
  c.momentum_buffers()[0] = b.momentum_buffers()[0].clone();
  c.set_step_count(b.step_count());
  run_steps(c, q, 5);
  EXPECT_EQ(resumed.to_vector(), straight.to_vector());
  EXPECT_EQ(c.step_count(), 10);
}

TEST(Sgd, SetLrZeroGradAndInvalidOptions) {
  Tensor p = Tensor::ones({4}).set_requires_grad(true);
  Sgd sgd({p}, {.lr = 0.5f});
  ops::sum(p).backward();
  sgd.set_lr(0.25f);
  sgd.step();
  EXPECT_EQ(p.to_vector(), std::vector<float>(4, 0.75f));  // 1 - 0.25 * 1, exact in binary
  sgd.zero_grad();
  EXPECT_FALSE(p.grad().defined());
  sgd.step();  // no gradient: skipped, as PyTorch skips p.grad is None
  EXPECT_EQ(p.to_vector(), std::vector<float>(4, 0.75f));
  EXPECT_THROW(Sgd({p}, {.lr = -1.0f}), std::invalid_argument);
  EXPECT_THROW(Sgd({p}, {.lr = 0.1f, .nesterov = true}), std::invalid_argument);
  EXPECT_THROW(Sgd({p}, {.lr = 0.1f, .momentum = 0.9f, .dampening = 0.5f, .nesterov = true}), std::invalid_argument);
  EXPECT_THROW(sgd.set_lr(-0.1f), std::invalid_argument);
}

}  // namespace
}  // namespace omniloc
