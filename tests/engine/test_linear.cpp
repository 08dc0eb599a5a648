// linear and matmul against PyTorch (forward and every gradient) and against a plain double-precision loop.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <string>

#include "common/test_util.h"
#include "engine/autograd.h"
#include "engine/ops.h"
#include "engine/random.h"
#include "engine/safetensors.h"

namespace omniloc {
namespace {

using test::oracle;

// Tolerance 1e-5 of the reference's scale: the references are float64 results of the float32 inputs, and
// float32 dot products of at most 300 terms of unit scale carry relative noise around 1e-6.
TEST(LinearVsTorch, ForwardAndGradients) {
  ASSERT_TRUE(test::have_torch());
  const std::string path = test::temp_dir() + "/linear.safetensors";
  test::run_python("ref_conv_ops.py", {"linear", path});
  const SafetensorsFile f = read_safetensors(path);
  const auto cases = nlohmann::json::parse(f.metadata.at("cases"));
  int linear_i = 0, matmul_i = 0;
  for (const auto& c : cases) {
    SCOPED_TRACE(c.dump());
    if (c["kind"] == "linear") {
      const std::string p = "l" + std::to_string(linear_i++) + ".";
      Tensor x = oracle(f, p + "x").set_requires_grad(true);
      Tensor w = oracle(f, p + "w").set_requires_grad(true);
      Tensor b = c["bias"].get<bool>() ? oracle(f, p + "b").set_requires_grad(true) : Tensor();
      Tensor y = ops::linear(x, w, b);
      EXPECT_TRUE(test::close_to_scale(y, oracle(f, p + "y"), 1e-5));
      backward(y, oracle(f, p + "gy"));
      EXPECT_TRUE(test::close_to_scale(x.grad(), oracle(f, p + "gx"), 1e-5)) << "grad x";
      EXPECT_TRUE(test::close_to_scale(w.grad(), oracle(f, p + "gw"), 1e-5)) << "grad w";
      if (b.defined()) {
        EXPECT_TRUE(test::close_to_scale(b.grad(), oracle(f, p + "gb"), 1e-5)) << "grad b";
      }
    } else {
      const std::string p = "m" + std::to_string(matmul_i++) + ".";
      Tensor a = oracle(f, p + "a").set_requires_grad(true);
      Tensor bm = oracle(f, p + "b").set_requires_grad(true);
      Tensor y = ops::matmul(a, bm);
      EXPECT_TRUE(test::close_to_scale(y, oracle(f, p + "y"), 1e-5));
      backward(y, oracle(f, p + "gy"));
      EXPECT_TRUE(test::close_to_scale(a.grad(), oracle(f, p + "ga"), 1e-5)) << "grad a";
      EXPECT_TRUE(test::close_to_scale(bm.grad(), oracle(f, p + "gb"), 1e-5)) << "grad b";
    }
  }
  EXPECT_EQ(linear_i, 4);
  EXPECT_EQ(matmul_i, 3);
}

// y = x W^T + b is linear in every operand, so the gradients of L = sum(y * r) are closed forms; checked here
// against a double-precision loop on small integers, where float results are exact.
TEST(Linear, GradientsEqualTheClosedFormsOnSmallIntegers) {
  Rng rng(9);
  auto ints = [&](Shape s) {
    Tensor t = Tensor::empty(s);
    for (int64_t i = 0; i < t.numel(); ++i) t.data()[i] = static_cast<float>(rng.uniform_int(7) - 3);
    return t;
  };
  const int64_t m = 6, in = 11, out = 5;
  Tensor x = ints({2, 3, in}).set_requires_grad(true), w = ints({out, in}).set_requires_grad(true);
  Tensor b = ints({out}).set_requires_grad(true), r = ints({2, 3, out});
  Tensor y = ops::linear(x, w, b);
  ASSERT_EQ(y.shape(), (Shape{2, 3, out}));
  backward(y, r);
  const float *xp = x.data(), *wp = w.data(), *rp = r.data();
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = 0; j < out; ++j) {
      double acc = b.data()[j];
      for (int64_t k = 0; k < in; ++k) acc += double(xp[i * in + k]) * wp[j * in + k];
      EXPECT_EQ(y.data()[i * out + j], acc);
    }
  for (int64_t i = 0; i < m; ++i)
    for (int64_t k = 0; k < in; ++k) {
      double acc = 0;
      for (int64_t j = 0; j < out; ++j) acc += double(rp[i * out + j]) * wp[j * in + k];
      EXPECT_EQ(x.grad().data()[i * in + k], acc);
    }
  for (int64_t j = 0; j < out; ++j) {
    double gb = 0;
    for (int64_t i = 0; i < m; ++i) gb += rp[i * out + j];
    EXPECT_EQ(b.grad().data()[j], gb);
    for (int64_t k = 0; k < in; ++k) {
      double acc = 0;
      for (int64_t i = 0; i < m; ++i) acc += double(rp[i * out + j]) * xp[i * in + k];
      EXPECT_EQ(w.grad().data()[j * in + k], acc);
    }
  }
}

TEST(Linear, BadShapesThrow) {
  EXPECT_THROW(ops::linear(Tensor::zeros({2, 3}), Tensor::zeros({4, 5}), Tensor()), std::invalid_argument);
  EXPECT_THROW(ops::linear(Tensor::zeros({2, 3}), Tensor::zeros({4, 3}), Tensor::zeros({3})), std::invalid_argument);
  EXPECT_THROW(ops::matmul(Tensor::zeros({2, 3}), Tensor::zeros({4, 3})), std::invalid_argument);
  EXPECT_THROW(ops::matmul(Tensor::zeros({2, 3, 1}), Tensor::zeros({3, 3})), std::invalid_argument);
}

}  // namespace
}  // namespace omniloc
