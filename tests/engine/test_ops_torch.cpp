// Every non-conv op's forward and gradients against PyTorch (tests/python/ref_ops.py), on awkward shapes: odd
// channel counts, sizes that are not multiples of 16, broadcasts, BN train/eval with the running-stat update,
// N = 1. All cases go to one python run (set up once for the suite); the oracle computes in float64 from our
// float32 inputs, so the tolerances below bound only our float32 rounding.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "common/test_util.h"
#include "engine/autograd.h"
#include "engine/ops.h"
#include "engine/random.h"
#include "engine/safetensors.h"

namespace omniloc {
namespace {

// The batch-norm cases: five plain ones ("bn_0".."bn_4"), then those with the ReLU after it ("bn_relu_0"..).
std::string bn_case_name(size_t k) { return k < 5 ? "bn_" + std::to_string(k) : "bn_relu_" + std::to_string(k - 5); }
const struct {
  Shape shape;
  bool training;
} kBnAddReluCases[] = {{{4, 5, 6, 7}, true}, {{2, 3, 3, 100}, true}, {{2, 7, 3, 17}, false}};

struct Oracle {
  std::map<std::string, Tensor> in, out;
  nlohmann::json cases = nlohmann::json::array();
  Rng rng{2024};

  void input(const std::string& c, const std::string& key, const Tensor& t) { in[c + "." + key] = t; }
  Tensor random(const Shape& s, float lo = -3, float hi = 3) { return Tensor::uniform(s, rng, lo, hi); }
  // gy with y's element count (python reshapes it to y's shape).
  void grad_output(const std::string& c, int64_t numel) { input(c, "gy", random({numel}, -1, 1)); }
};

Oracle& oracle() {
  static Oracle* o = nullptr;
  if (o) return *o;
  o = new Oracle();
  Oracle& r = *o;
  auto add_case = [&](nlohmann::json c) { r.cases.push_back(std::move(c)); };

  // Activations: values spread over [-8, 8] plus every kink exactly, so PyTorch's kink conventions are checked.
  for (const char* op : {"relu", "relu6", "hardswish", "hardsigmoid", "silu", "sigmoid", "gelu"}) {
    const std::string c = std::string("unary_") + op;
    Tensor x = r.random({3, 5, 7, 9}, -8, 8);
    const float kinks[] = {0.0f, 3.0f, -3.0f, 6.0f, -6.0f};
    for (int i = 0; i < 5; ++i) x.data()[i * 13] = kinks[i];
    r.input(c, "x", x);
    r.grad_output(c, x.numel());
    add_case({{"name", c}, {"op", op}});
  }
  // Broadcasting: same shape, SE gate, layer scale, bias, both-sides broadcasts, a scalar.
  const std::vector<std::pair<Shape, Shape>> pairs = {
      {{2, 3, 4, 5}, {2, 3, 4, 5}}, {{2, 6, 5, 7}, {2, 6, 1, 1}}, {{2, 6, 5, 7}, {6, 1, 1}},
      {{4, 5}, {5}},               {{3, 1, 5}, {4, 1}},         {{1}, {3, 4}},
      {{2, 3, 1, 5}, {1, 3, 4, 1}}, {{6, 1, 1}, {2, 6, 5, 7}}};
  for (const char* op : {"add", "mul"}) {
    for (size_t k = 0; k < pairs.size(); ++k) {
      const std::string c = std::string(op) + "_" + std::to_string(k);
      Tensor a = r.random(pairs[k].first), b = r.random(pairs[k].second);
      r.input(c, "a", a);
      r.input(c, "b", b);
      NoGradGuard ng;
      r.grad_output(c, std::string(op) == "add" ? ops::add(a, b).numel() : ops::mul(a, b).numel());
      add_case({{"name", c}, {"op", op}});
    }
  }
  {
    r.input("scale", "x", r.random({5, 17}));
    r.grad_output("scale", 85);
    add_case({{"name", "scale"}, {"op", "scale"}, {"factor", -0.37}});
    for (const char* op : {"sum", "mean"}) {
      r.input(op, "x", r.random({3, 4, 33}));
      r.grad_output(op, 1);
      add_case({{"name", op}, {"op", op}});
    }
  }
  // BatchNorm: [N, C, H, W] with odd C, [N, C], N = 1 with spatial extent; train and eval; both momenta.
  // With the ReLU after it (bn_relu_*): the same cases and one whose rows (3 x 100 pixels) are longer than the
  // kernels' float summing block.
  struct BnCase {
    Shape shape;
    bool training;
    double momentum, eps;
    bool relu = false;
  };
  std::vector<BnCase> bn = {{{4, 5, 6, 7}, true, 0.1, 1e-5}, {{8, 3}, true, 0.01, 1e-3},
                            {{1, 3, 5, 5}, true, 0.1, 1e-3}, {{4, 5, 6, 7}, false, 0.1, 1e-5},
                            {{2, 7, 3, 17}, false, 0.01, 1e-3}};
  for (size_t k = 0, n = bn.size(); k < n; ++k) bn.push_back({bn[k].shape, bn[k].training, bn[k].momentum, bn[k].eps, true});
  bn.push_back({{2, 3, 3, 100}, true, 0.1, 1e-5, true});
  for (size_t k = 0; k < bn.size(); ++k) {
    const std::string c = bn_case_name(k);
    const int64_t C = bn[k].shape[1];
    Tensor x = r.random(bn[k].shape, -2, 4);  // a non-zero mean, as real activations have
    r.input(c, "x", x);
    r.input(c, "weight", r.random({C}, 0.5, 1.5));
    r.input(c, "bias", r.random({C}, -1, 1));
    r.input(c, "running_mean", r.random({C}, -1, 1));
    r.input(c, "running_var", r.random({C}, 0.5, 2));
    r.grad_output(c, x.numel());
    add_case({{"name", c}, {"op", "batch_norm"}, {"training", bn[k].training}, {"momentum", bn[k].momentum},
              {"eps", bn[k].eps}, {"relu", bn[k].relu}});
  }
  // relu(batch_norm(x) + residual): train (a row shorter and one longer than the summing block) and eval.
  for (size_t k = 0; k < std::size(kBnAddReluCases); ++k) {
    const std::string c = "bn_add_relu_" + std::to_string(k);
    const Shape& shape = kBnAddReluCases[k].shape;
    const int64_t C = shape[1];
    r.input(c, "x", r.random(shape, -2, 4));
    r.input(c, "weight", r.random({C}, 0.5, 1.5));
    r.input(c, "bias", r.random({C}, -1, 1));
    r.input(c, "running_mean", r.random({C}, -1, 1));
    r.input(c, "running_var", r.random({C}, 0.5, 2));
    r.input(c, "residual", r.random(shape, -1.5, 1.5));
    r.grad_output(c, shape_numel(shape));
    add_case({{"name", c}, {"op", "batch_norm"}, {"training", kBnAddReluCases[k].training}, {"momentum", 0.1},
              {"eps", 1e-5}, {"residual", true}});
  }
  // LayerNorms: ConvNeXt's LayerNorm2d on NCHW (odd C, N = 1, 1x1 pixels after pooling) and nn.LayerNorm.
  const std::vector<std::pair<std::string, Shape>> ln = {
      {"layer_norm_channels", {2, 5, 3, 7}}, {"layer_norm_channels", {1, 3, 4, 4}},
      {"layer_norm_channels", {2, 33, 1, 1}}, {"layer_norm", {6, 9}},
      {"layer_norm", {2, 3, 5, 19}},         {"layer_norm", {1, 7}}};
  for (size_t k = 0; k < ln.size(); ++k) {
    const std::string c = "ln_" + std::to_string(k);
    const int64_t C = ln[k].first == "layer_norm" ? ln[k].second.back() : ln[k].second[1];
    Tensor x = r.random(ln[k].second, -2, 4);
    r.input(c, "x", x);
    r.input(c, "weight", r.random({C}, 0.5, 1.5));
    r.input(c, "bias", r.random({C}, -1, 1));
    r.grad_output(c, x.numel());
    add_case({{"name", c}, {"op", ln[k].first}, {"eps", 1e-6}});
  }
  for (const char* op : {"softmax", "log_softmax"}) {
    for (const Shape& s : {Shape{4, 9}, Shape{2, 3, 17}}) {
      const std::string c = std::string(op) + "_" + std::to_string(s.size());
      Tensor x = r.random(s, -6, 6);
      r.input(c, "x", x);
      r.grad_output(c, x.numel());
      add_case({{"name", c}, {"op", op}});
    }
  }
  {
    Tensor x = r.random({5, 9}, -4, 4);
    x.data()[3] = 60.0f;  // a large logit: the max-shift must keep exp finite
    r.input("ce", "x", x);
    r.input("ce", "targets", Tensor::from_vector({5}, {0, 8, 3, 3, 5}));
    r.grad_output("ce", 1);
    add_case({{"name", "ce"}, {"op", "cross_entropy"}});
  }
  for (const auto& [c, dims] : std::vector<std::pair<std::string, std::vector<int64_t>>>{
           {"permute_nhwc", {0, 2, 3, 1}}, {"permute_mix", {3, 1, 0, 2}}}) {
    Tensor x = r.random({2, 3, 4, 5});
    r.input(c, "x", x);
    r.grad_output(c, x.numel());
    add_case({{"name", c}, {"op", "permute"}, {"dims", dims}});
  }

  // One python run for all of it.
  const std::string dir = test::temp_dir("ops_oracle");
  SafetensorsFile f;
  f.metadata["cases"] = r.cases.dump();
  for (const auto& [k, t] : r.in) f.tensors.emplace_back(k, RawTensor::from_tensor(t));
  write_safetensors(dir + "/in.safetensors", f);
  test::run_python("ref_ops.py", {dir + "/in.safetensors", dir + "/out.safetensors"});
  const SafetensorsFile g = read_safetensors(dir + "/out.safetensors");
  for (const auto& [k, raw] : g.tensors) r.out[k] = raw.to_float_tensor();
  return r;
}

Tensor in(const std::string& c, const std::string& k) {
  auto it = oracle().in.find(c + "." + k);
  if (it == oracle().in.end()) throw std::runtime_error("no input " + c + "." + k);
  return it->second.clone();
}
Tensor expected(const std::string& c, const std::string& k) {
  auto it = oracle().out.find(c + "." + k);
  if (it == oracle().out.end()) throw std::runtime_error("oracle gave no " + c + "." + k);
  return it->second;
}

// Runs `op` on the case's inputs (as leaves requiring grad), back-propagates the case's gy, and compares the
// output and every input's gradient with the oracle.
void check_case(const std::string& c, const std::vector<std::string>& keys,
                const std::function<Tensor(std::vector<Tensor>&)>& op, double atol, double rtol) {
  std::vector<Tensor> leaves;
  for (const auto& k : keys) leaves.push_back(in(c, k).set_requires_grad(true));
  Tensor y = op(leaves);
  Tensor want = expected(c, "y");
  // oracle_io writes a 0-d result as [1] (numpy's ascontiguousarray): compare losses and sums by value.
  if (y.dim() == 0 && want.numel() == 1) want = want.view({});
  EXPECT_TRUE(test::all_close(y, want, atol, rtol)) << c << " forward";
  backward(y, in(c, "gy").view(y.shape()));
  for (size_t i = 0; i < keys.size(); ++i) {
    ASSERT_TRUE(leaves[i].grad().defined()) << c << " no gradient for " << keys[i];
    EXPECT_TRUE(test::all_close(leaves[i].grad(), expected(c, "grad." + keys[i]), atol, rtol))
        << c << " gradient of " << keys[i];
  }
}

TEST(OpsVsTorch, Activations) {
  ASSERT_TRUE(test::have_torch());
  // float32 evaluation: a few ulp relative (1e-5 leaves margin); 1e-6 absolute covers GELU's negative tail,
  // where 1 + erf(x / sqrt 2) cancels, and the polynomial exp of sigmoid / silu.
  const std::map<std::string, Tensor (*)(const Tensor&)> fns = {
      {"relu", ops::relu},   {"relu6", ops::relu6},     {"hardswish", ops::hardswish}, {"hardsigmoid", ops::hardsigmoid},
      {"silu", ops::silu},   {"sigmoid", ops::sigmoid}, {"gelu", ops::gelu}};
  for (const auto& [name, fn] : fns)
    check_case("unary_" + name, {"x"}, [fn = fn](std::vector<Tensor>& v) { return fn(v[0]); }, 1e-6, 1e-5);
}

TEST(OpsVsTorch, AddMulBroadcasting) {
  ASSERT_TRUE(test::have_torch());
  // One float rounding per element; reduced gradients sum at most 70 terms in double: 1e-5 relative.
  for (size_t k = 0; k < 8; ++k) {
    check_case("add_" + std::to_string(k), {"a", "b"}, [](std::vector<Tensor>& v) { return ops::add(v[0], v[1]); },
               1e-6, 1e-5);
    check_case("mul_" + std::to_string(k), {"a", "b"}, [](std::vector<Tensor>& v) { return ops::mul(v[0], v[1]); },
               1e-6, 1e-5);
  }
}

TEST(OpsVsTorch, ScaleSumMean) {
  ASSERT_TRUE(test::have_torch());
  check_case("scale", {"x"}, [](std::vector<Tensor>& v) { return ops::scale(v[0], -0.37f); }, 1e-7, 1e-6);
  check_case("sum", {"x"}, [](std::vector<Tensor>& v) { return ops::sum(v[0]); }, 1e-5, 1e-6);
  check_case("mean", {"x"}, [](std::vector<Tensor>& v) { return ops::mean(v[0]); }, 1e-7, 1e-6);
}

TEST(OpsVsTorch, BatchNormTrainAndEvalWithRunningStats) {
  ASSERT_TRUE(test::have_torch());
  struct Mode {
    bool training;
    float momentum, eps;
    bool relu = false;
  };
  std::vector<Mode> modes = {{true, 0.1f, 1e-5f}, {true, 0.01f, 1e-3f}, {true, 0.1f, 1e-3f}, {false, 0.1f, 1e-5f},
                             {false, 0.01f, 1e-3f}};
  for (size_t k = 0, n = modes.size(); k < n; ++k)
    modes.push_back({modes[k].training, modes[k].momentum, modes[k].eps, true});
  modes.push_back({true, 0.1f, 1e-5f, true});
  for (size_t k = 0; k < modes.size(); ++k) {
    const std::string c = bn_case_name(k);
    Tensor rm = in(c, "running_mean"), rv = in(c, "running_var");
    const ops::BatchNormOptions options{modes[k].training, modes[k].momentum, modes[k].eps, modes[k].relu};
    // Statistics in double, the normalisation as one float multiply-add: 1e-5 relative + 1e-5 absolute on O(1)
    // values; the input gradient's three-term cancellation costs another order near zero, hence 2e-5.
    check_case(c, {"x", "weight", "bias"},
               [&](std::vector<Tensor>& v) { return ops::batch_norm(v[0], v[1], v[2], rm, rv, options); }, 2e-5, 1e-5);
    EXPECT_TRUE(test::all_close(rm, expected(c, "running_mean"), 1e-6, 1e-6)) << c;
    EXPECT_TRUE(test::all_close(rv, expected(c, "running_var"), 1e-6, 1e-6)) << c;
  }
}

TEST(OpsVsTorch, BatchNormAddRelu) {
  ASSERT_TRUE(test::have_torch());
  for (size_t k = 0; k < std::size(kBnAddReluCases); ++k) {
    const std::string c = "bn_add_relu_" + std::to_string(k);
    Tensor rm = in(c, "running_mean"), rv = in(c, "running_var");
    const ops::BatchNormOptions options{.training = kBnAddReluCases[k].training, .momentum = 0.1f, .eps = 1e-5f};
    // As batch norm's (one more exact float add before the ReLU).
    check_case(c, {"x", "weight", "bias", "residual"}, [&](std::vector<Tensor>& v) {
      return ops::batch_norm_add_relu(v[0], v[1], v[2], rm, rv, v[3], options);
    }, 2e-5, 1e-5);
    EXPECT_TRUE(test::all_close(rm, expected(c, "running_mean"), 1e-6, 1e-6)) << c;
    EXPECT_TRUE(test::all_close(rv, expected(c, "running_var"), 1e-6, 1e-6)) << c;
  }
}

TEST(OpsVsTorch, LayerNorms) {
  ASSERT_TRUE(test::have_torch());
  const bool channels[] = {true, true, true, false, false, false};
  for (size_t k = 0; k < std::size(channels); ++k) {
    const bool ch = channels[k];
    // As batch norm: double statistics, mean/invstd saved in float: 2e-5 absolute, 1e-5 relative.
    check_case("ln_" + std::to_string(k), {"x", "weight", "bias"}, [ch](std::vector<Tensor>& v) {
      return ch ? ops::layer_norm_channels(v[0], v[1], v[2], 1e-6f) : ops::layer_norm(v[0], v[1], v[2], 1e-6f);
    }, 2e-5, 1e-5);
  }
}

TEST(OpsVsTorch, SoftmaxLogSoftmaxCrossEntropy) {
  ASSERT_TRUE(test::have_torch());
  for (const char* s : {"_2", "_3"}) {
    check_case(std::string("softmax") + s, {"x"}, [](std::vector<Tensor>& v) { return ops::softmax(v[0]); }, 1e-7,
               1e-5);
    check_case(std::string("log_softmax") + s, {"x"}, [](std::vector<Tensor>& v) { return ops::log_softmax(v[0]); },
               1e-6, 1e-5);
  }
  const std::vector<int64_t> targets{0, 8, 3, 3, 5};
  check_case("ce", {"x"}, [&](std::vector<Tensor>& v) { return ops::cross_entropy(v[0], targets); }, 1e-6, 1e-5);
}

TEST(OpsVsTorch, Permute) {
  ASSERT_TRUE(test::have_torch());
  // A copy: exact.
  check_case("permute_nhwc", {"x"}, [](std::vector<Tensor>& v) { return ops::permute(v[0], {0, 2, 3, 1}); }, 0, 0);
  check_case("permute_mix", {"x"}, [](std::vector<Tensor>& v) { return ops::permute(v[0], {3, 1, 0, 2}); }, 0, 0);
}

}  // namespace
}  // namespace omniloc
