// max_pool2d and adaptive_avg_pool2d: PyTorch parity (forward and gradients), central differences on the
// templated kernels in double, PyTorch's output-size rules and NaN behaviour.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "common/test_util.h"
#include "engine/autograd.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/pool.h"
#include "engine/kernels/pool_fast.h"
#include "engine/ops.h"
#include "engine/random.h"
#include "engine/safetensors.h"
#include "engine/threading.h"

namespace omniloc {
namespace {

using test::oracle;

// Max-pool picks an input value, so its forward must match exactly; its gradient sums the upstream gradients of
// the (up to 4) overlapping windows sharing an argmax, in another order than the float64 reference, hence 1e-6
// of the scale; average pooling adds at most ~40 values, so 1e-6 of the scale covers float32 rounding too.
TEST(PoolingVsTorch, MaxAndAdaptiveAverageForwardAndGradients) {
  ASSERT_TRUE(test::have_torch());
  const std::string path = test::temp_dir() + "/pool.safetensors";
  test::run_python("ref_conv_ops.py", {"pool", path});
  const SafetensorsFile f = read_safetensors(path);
  const auto cases = nlohmann::json::parse(f.metadata.at("cases"));
  int max_i = 0, avg_i = 0;
  for (const auto& c : cases) {
    SCOPED_TRACE(c.dump());
    if (c["kind"] == "max") {
      const std::string p = "p" + std::to_string(max_i++) + ".";
      Tensor x = oracle(f, p + "x").set_requires_grad(true);
      ops::MaxPool2dOptions o;
      o.kernel_h = c["kernel"][0], o.kernel_w = c["kernel"][1];
      o.stride_h = c["stride"][0], o.stride_w = c["stride"][1];
      o.pad_h = c["pad"][0], o.pad_w = c["pad"][1];
      o.ceil_mode = c["ceil"];
      Tensor y = ops::max_pool2d(x, o);
      EXPECT_TRUE(test::all_close(y, oracle(f, p + "y"), 0, 0));
      backward(y, oracle(f, p + "gy"));
      EXPECT_TRUE(test::close_to_scale(x.grad(), oracle(f, p + "gx"), 1e-6)) << "grad x";
    } else {
      const std::string p = "a" + std::to_string(avg_i++) + ".";
      Tensor x = oracle(f, p + "x").set_requires_grad(true);
      Tensor y = ops::adaptive_avg_pool2d(x, c["out"][0], c["out"][1]);
      EXPECT_TRUE(test::close_to_scale(y, oracle(f, p + "y"), 1e-6));
      backward(y, oracle(f, p + "gy"));
      EXPECT_TRUE(test::close_to_scale(x.grad(), oracle(f, p + "gx"), 1e-6)) << "grad x";
    }
  }
  EXPECT_EQ(max_i, 6);
  EXPECT_EQ(avg_i, 5);
}

// AlexNet at 128x512: its last feature map is 3x15, pooled to 6x6. On W the bins overlap:
// [0,3) [2,5) [5,8) [7,10) [10,13) [12,15) (docs: /work/shared/architectures.md); on H each row is repeated.
TEST(AdaptiveAvgPool, AlexNetBinsFrom3x15) {
  std::vector<float> v(45);
  for (int i = 0; i < 45; ++i) v[i] = static_cast<float>(i);
  Tensor y = ops::adaptive_avg_pool2d(Tensor::from_vector({1, 1, 3, 15}, v), 6, 6);
  const int starts[6] = {0, 2, 5, 7, 10, 12};
  for (int oh = 0; oh < 6; ++oh)
    for (int ow = 0; ow < 6; ++ow) {
      const int row = oh / 2;  // bins on H: [floor(i/2), ceil((i+1)/2)) = one row, each used twice
      const double expected = row * 15 + starts[ow] + 1.0;  // mean of three consecutive integers
      EXPECT_FLOAT_EQ(y.at({0, 0, oh, ow}), expected) << oh << "," << ow;
    }
}

// In double, on inputs that are distinct by at least 0.01 (a shuffled ramp), so no window's maximum changes
// within the +-1e-5 step: max-pool is then locally linear and the differences are exact up to rounding.
TEST(PoolKernels, GradientsMatchCentralDifferencesInDouble) {
  Rng rng(4);
  kernels::PoolGeometry g;
  g.planes = 2, g.in_h = 7, g.in_w = 9, g.kernel_h = 3, g.kernel_w = 2, g.stride_h = 2, g.stride_w = 2;
  g.pad_h = 1, g.pad_w = 1;
  g.out_h = kernels::pool_output_size(g.in_h, 3, 2, 1, true);
  g.out_w = kernels::pool_output_size(g.in_w, 2, 2, 1, false);
  const int64_t nx = g.planes * g.in_h * g.in_w, ny = g.planes * g.out_h * g.out_w;
  std::vector<double> x(nx), r(ny);
  for (int64_t i = 0; i < nx; ++i) x[i] = 0.01 * i;
  for (int64_t i = nx - 1; i > 0; --i) std::swap(x[i], x[rng.uniform_int(i + 1)]);
  for (auto& v : r) v = rng.normal();
  std::vector<int32_t> arg(ny);
  auto max_loss = [&]() {
    std::vector<double> y(ny);
    kernels::max_pool2d_forward<double>(g, x.data(), y.data(), arg.data());
    double s = 0;
    for (int64_t i = 0; i < ny; ++i) s += y[i] * r[i];
    return s;
  };
  max_loss();
  std::vector<double> gx(nx);
  kernels::max_pool2d_backward<double>(g, r.data(), arg.data(), gx.data());
  test::expect_central_differences(x, gx, max_loss, {.eps = 1e-5, .abs_tol = 1e-8});

  kernels::PoolGeometry a;
  a.planes = 2, a.in_h = 5, a.in_w = 11, a.out_h = 3, a.out_w = 4;
  const int64_t ax = a.planes * a.in_h * a.in_w, ay = a.planes * a.out_h * a.out_w;
  std::vector<double> xa(ax), ra(ay), ga(ax);
  for (auto& v : xa) v = rng.normal();
  for (auto& v : ra) v = rng.normal();
  auto avg_loss = [&]() {
    std::vector<double> y(ay);
    kernels::adaptive_avg_pool2d_forward<double>(a, xa.data(), y.data());
    double s = 0;
    for (int64_t i = 0; i < ay; ++i) s += y[i] * ra[i];
    return s;
  };
  kernels::adaptive_avg_pool2d_backward<double>(a, ra.data(), ga.data());
  test::expect_central_differences(xa, ga, avg_loss, {.eps = 1e-5, .abs_tol = 1e-8});
}

TEST(MaxPool, OutputSizesFollowPyTorchIncludingCeilMode) {
  // (in, kernel, stride, pad, ceil) -> PyTorch's size.
  EXPECT_EQ(kernels::pool_output_size(15, 3, 2, 0, false), 7);
  EXPECT_EQ(kernels::pool_output_size(64, 3, 2, 1, false), 32);
  EXPECT_EQ(kernels::pool_output_size(14, 3, 2, 0, true), 7);
  EXPECT_EQ(kernels::pool_output_size(14, 3, 2, 0, false), 6);
  EXPECT_EQ(kernels::pool_output_size(10, 3, 3, 1, true), 4);  // ceil gives 5, whose window starts at 12 >= 10+1
}

TEST(MaxPool, TiesGoToTheFirstMaximumAndNaNPropagates) {
  Tensor x = Tensor::from_vector({1, 1, 2, 2}, {5, 5, 5, 5}).set_requires_grad(true);
  Tensor y = ops::max_pool2d(x, {.kernel_h = 2, .kernel_w = 2, .stride_h = 2, .stride_w = 2});
  backward(ops::sum(y));
  EXPECT_EQ(x.grad().to_vector(), (std::vector<float>{1, 0, 0, 0}));
  const float nan = std::numeric_limits<float>::quiet_NaN();
  Tensor xn = Tensor::from_vector({1, 1, 2, 2}, {1, nan, 7, 2});
  EXPECT_TRUE(std::isnan(ops::max_pool2d(xn, {.kernel_h = 2, .kernel_w = 2, .stride_h = 2, .stride_w = 2}).item()));
}

TEST(Pooling, BadArgumentsThrow) {
  Tensor x = Tensor::zeros({1, 1, 4, 4});
  EXPECT_THROW(ops::max_pool2d(x, {.kernel_h = 2, .kernel_w = 2, .pad_h = 2}), std::invalid_argument);
  EXPECT_THROW(ops::max_pool2d(x, {.kernel_h = 5, .kernel_w = 5}), std::invalid_argument);
  EXPECT_THROW(ops::max_pool2d(x, {.kernel_h = 2, .kernel_w = 2, .stride_h = 0}), std::invalid_argument);
  EXPECT_THROW(ops::max_pool2d(Tensor::zeros({4, 4}), {}), std::invalid_argument);
  EXPECT_THROW(ops::adaptive_avg_pool2d(x, 0, 1), std::invalid_argument);
}

// ---- inference fast paths (engine/kernels/pool_fast.h) against the reference kernels ------------------------

// Bit patterns, so -0 vs +0 and the NaN payload count too.
::testing::AssertionResult same_bits(const std::vector<float>& got, const std::vector<float>& want) {
  for (size_t i = 0; i < got.size(); ++i)
    if (std::memcmp(&got[i], &want[i], sizeof(float)) != 0)
      return ::testing::AssertionFailure() << "element " << i << ": " << got[i] << ", expected " << want[i];
  return ::testing::AssertionSuccess();
}

// Small integers (many ties), signed zeros, +-inf and NaNs with distinct payloads: the fast max-pool must give
// the reference's output bit for bit (same element on ties, the last NaN of the window).
std::vector<float> awkward_values(int64_t n, Rng& rng) {
  std::vector<float> v(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    const int r = static_cast<int>(rng.uniform_int(40));
    if (r == 0) v[i] = std::numeric_limits<float>::infinity();
    else if (r <= 2) v[i] = -std::numeric_limits<float>::infinity();
    else if (r == 3) {
      const uint32_t bits = 0x7fc00000u | static_cast<uint32_t>(rng.uniform_int(1 << 20));  // quiet NaN, own payload
      std::memcpy(&v[i], &bits, sizeof bits);
    } else if (r <= 8) v[i] = r % 2 ? -0.0f : 0.0f;
    else v[i] = static_cast<float>(rng.uniform_int(7) - 3);
  }
  return v;
}

struct PoolCase {
  int64_t planes, in_h, in_w;
  int kh, kw, sh, sw, ph, pw;
  bool ceil;
};

// The stem (3x3 s2 p1) at odd and vector-edge widths, AlexNet's 3x3 s2 (ceil too), stride 1, asymmetric
// kernels and strides, stride 3 (the scalar row path), 1x1, planes narrower than one vector, and unpadded rows
// read in place (AlexNet's first pool exactly, stride 1, ceil mode's window past the row's end).
std::vector<PoolCase> max_pool_cases() {
  return {{3, 64, 256, 3, 3, 2, 2, 1, 1, false}, {5, 9, 37, 3, 3, 2, 2, 1, 1, false}, {2, 17, 33, 3, 3, 2, 2, 1, 1, true},
          {4, 15, 31, 3, 3, 2, 2, 0, 0, false},  {3, 14, 30, 3, 3, 2, 2, 0, 0, true},  {2, 7, 40, 3, 3, 1, 1, 1, 1, false},
          {2, 6, 17, 2, 2, 2, 2, 0, 0, false},   {3, 8, 19, 2, 3, 1, 2, 1, 1, true},   {2, 11, 23, 5, 5, 3, 3, 2, 2, false},
          {2, 10, 10, 3, 3, 3, 3, 1, 1, true},   {1, 5, 5, 1, 1, 1, 1, 0, 0, false},   {6, 3, 2, 3, 2, 2, 1, 1, 1, true},
          {2, 1, 1, 1, 1, 1, 1, 0, 0, false},    {2, 4, 70, 4, 4, 2, 2, 2, 2, true},   {64, 31, 127, 3, 3, 2, 2, 0, 0, false},
          {3, 9, 45, 3, 3, 1, 1, 0, 0, false},   {2, 5, 33, 2, 2, 1, 1, 0, 0, true}};
}

kernels::PoolGeometry geometry_of(const PoolCase& c) {
  kernels::PoolGeometry g;
  g.planes = c.planes, g.in_h = c.in_h, g.in_w = c.in_w, g.kernel_h = c.kh, g.kernel_w = c.kw;
  g.stride_h = c.sh, g.stride_w = c.sw, g.pad_h = c.ph, g.pad_w = c.pw;
  g.out_h = kernels::pool_output_size(c.in_h, c.kh, c.sh, c.ph, c.ceil);
  g.out_w = kernels::pool_output_size(c.in_w, c.kw, c.sw, c.pw, c.ceil);
  return g;
}

std::string describe(const PoolCase& c, kernels::Isa isa, int threads) {
  return std::string(kernels::isa_name(isa)) + " " + std::to_string(threads) + " threads, " +
         std::to_string(c.planes) + "x" + std::to_string(c.in_h) + "x" + std::to_string(c.in_w) + " k" +
         std::to_string(c.kh) + "x" + std::to_string(c.kw) + " s" + std::to_string(c.sh) + "x" +
         std::to_string(c.sw) + " p" + std::to_string(c.ph) + "x" + std::to_string(c.pw) + " ceil " +
         std::to_string(c.ceil);
}

TEST(PoolFastPath, MaxPoolEqualsReferenceBitForBitOnEveryIsa) {
  Rng rng(31);
  for (const PoolCase& c : max_pool_cases()) {
    const kernels::PoolGeometry g = geometry_of(c);
    const std::vector<float> x = awkward_values(g.planes * g.in_h * g.in_w, rng);
    std::vector<float> want(static_cast<size_t>(g.planes * g.out_h * g.out_w));
    std::vector<int32_t> argmax(want.size());
    kernels::max_pool2d_forward<float>(g, x.data(), want.data(), argmax.data());
    for (kernels::Isa isa : kernels::supported_isas())
      for (int threads : {1, 2}) {
        kernels::ScopedIsa scoped(isa);
        ScopedNumThreads nt(threads);
        std::vector<float> got(want.size(), 123.0f);
        kernels::max_pool2d_forward_fast(g, x.data(), got.data());
        EXPECT_TRUE(same_bits(got, want)) << describe(c, isa, threads);
      }
  }
}

// The training forward's fast path: the reference's values bit for bit and its argmax index for index (the first
// of tied maxima, the last NaN), for the same awkward values and shapes, on every ISA and thread count.
TEST(PoolFastPath, MaxPoolWithArgmaxEqualsReferenceOnEveryIsa) {
  Rng rng(33);
  for (const PoolCase& c : max_pool_cases()) {
    const kernels::PoolGeometry g = geometry_of(c);
    const std::vector<float> x = awkward_values(g.planes * g.in_h * g.in_w, rng);
    std::vector<float> want(static_cast<size_t>(g.planes * g.out_h * g.out_w));
    std::vector<int32_t> want_index(want.size());
    kernels::max_pool2d_forward<float>(g, x.data(), want.data(), want_index.data());
    for (kernels::Isa isa : kernels::supported_isas())
      for (int threads : {1, 2}) {
        kernels::ScopedIsa scoped(isa);
        ScopedNumThreads nt(threads);
        std::vector<float> got(want.size(), 123.0f);
        std::vector<int32_t> index(want.size(), -7);
        kernels::max_pool2d_forward_argmax_fast(g, x.data(), got.data(), index.data());
        EXPECT_TRUE(same_bits(got, want)) << describe(c, isa, threads);
        EXPECT_EQ(index, want_index) << describe(c, isa, threads);
      }
  }
}

// The op takes the fast path under NoGradGuard or for an input that needs no gradient, the argmax path otherwise;
// both outputs are the reference's.
TEST(PoolFastPath, MaxPoolOpWithAndWithoutGradientAgree) {
  Rng rng(32);
  const std::vector<float> v = awkward_values(2 * 3 * 13 * 29, rng);
  const ops::MaxPool2dOptions o{.kernel_h = 3, .kernel_w = 3, .stride_h = 2, .stride_w = 2, .pad_h = 1, .pad_w = 1};
  Tensor plain = ops::max_pool2d(Tensor::from_vector({2, 3, 13, 29}, v), o);
  Tensor with_grad = ops::max_pool2d(Tensor::from_vector({2, 3, 13, 29}, v).set_requires_grad(true), o);
  Tensor no_grad;
  {
    NoGradGuard guard;
    no_grad = ops::max_pool2d(Tensor::from_vector({2, 3, 13, 29}, v).set_requires_grad(true), o);
  }
  clear_tape();
  EXPECT_TRUE(same_bits(plain.to_vector(), with_grad.to_vector()));
  EXPECT_TRUE(same_bits(no_grad.to_vector(), with_grad.to_vector()));
}

// Global average: on small integers every partial sum is exact, so any summation order gives the reference's
// value exactly; NaN and infinities propagate as in the reference. Sizes around 1, 4 and 8 vectors.
TEST(PoolFastPath, GlobalAverageEqualsReferenceOnIntegersAndNonFinite) {
  Rng rng(33);
  for (int64_t hw : {1, 7, 15, 16, 17, 63, 64, 65, 129, 255, 4099}) {
    kernels::PoolGeometry g;
    g.planes = 5, g.in_h = 1, g.in_w = hw, g.out_h = 1, g.out_w = 1;
    std::vector<float> x(static_cast<size_t>(g.planes * hw));
    for (float& v : x) v = static_cast<float>(rng.uniform_int(9) - 4);
    x[static_cast<size_t>(hw - 1)] = std::numeric_limits<float>::quiet_NaN();  // plane 0
    x[static_cast<size_t>(hw + hw / 2)] = -std::numeric_limits<float>::infinity();  // plane 1
    if (hw > 1) {  // plane 2: +inf and -inf make NaN
      x[static_cast<size_t>(2 * hw)] = std::numeric_limits<float>::infinity();
      x[static_cast<size_t>(3 * hw - 1)] = -std::numeric_limits<float>::infinity();
    }
    std::vector<float> want(5);
    kernels::adaptive_avg_pool2d_forward<float>(g, x.data(), want.data());
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      std::vector<float> got(5);
      kernels::global_avg_pool2d_fast(g, x.data(), got.data());
      EXPECT_TRUE(same_bits(got, want)) << kernels::isa_name(isa) << " hw " << hw;
    }
  }
}

// Random floats: |fast - exact| <= (n + 1) eps mean(|x|), the summation bound for any order divided by n.
TEST(PoolFastPath, GlobalAverageOfRandomFloatsWithinSummationBound) {
  Rng rng(34);
  const double eps = std::numeric_limits<float>::epsilon() / 2;
  kernels::PoolGeometry g;
  g.planes = 40, g.in_h = 8, g.in_w = 33, g.out_h = 1, g.out_w = 1;
  const int64_t n = g.in_h * g.in_w;
  std::vector<float> x(static_cast<size_t>(g.planes * n));
  for (float& v : x) v = rng.uniform(-1.0f, 3.0f);
  for (kernels::Isa isa : kernels::supported_isas())
    for (int threads : {1, 2}) {
      kernels::ScopedIsa scoped(isa);
      ScopedNumThreads nt(threads);
      std::vector<float> got(static_cast<size_t>(g.planes));
      kernels::global_avg_pool2d_fast(g, x.data(), got.data());
      for (int64_t p = 0; p < g.planes; ++p) {
        double sum = 0, abs_sum = 0;
        for (int64_t i = 0; i < n; ++i) {
          sum += x[p * n + i];
          abs_sum += std::fabs(x[p * n + i]);
        }
        EXPECT_NEAR(got[p], sum / n, (n + 1) * eps * abs_sum / n) << kernels::isa_name(isa) << " plane " << p;
      }
    }
}

}  // namespace
}  // namespace omniloc
