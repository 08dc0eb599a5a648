// GEMV (sgemv_if_vector): every ISA's kernels against gemm_reference. As in test_gemm.cpp, small-integer inputs
// (values in -4..4, K <= 1200, so every partial sum is below 2^24) make any summation order exact: the result
// must EQUAL the reference bit for bit, padding of C included. Random floats are checked against a double
// reference within the classical summation bound.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemv.h"
#include "engine/random.h"
#include "engine/threading.h"
#include "tests/engine/gemm_cases.h"

namespace omniloc::kernels {
namespace {

using gemm_test::Case;
using gemm_test::describe;
using gemm_test::exactly_equal;
using gemm_test::kSentinel;
using gemm_test::make_operands;
using gemm_test::Operands;
using gemm_test::with_variants;
using gemm_test::within_summation_bound;

// Both vector forms (m == 1 and n == 1) at sizes around every kernel edge: K below, at and past one and two
// vectors (8, 16, 32 floats); outputs below, at and past the 4-row dot group, the 1/2/4/8-vector axpy blocks and
// the 256-output block; 1x1; and sizes past the 2^18-element threading threshold, whose split gives uneven
// blocks.
std::vector<Case> integer_cases() {
  std::vector<Case> shapes = {
      {1, 1, 1},     {1, 1, 37},     {1, 2, 1},      {1, 7, 5},     {1, 17, 33},    {1, 100, 300},
      {1, 300, 1},   {1, 129, 16},   {1, 513, 31},   {1, 4097, 65}, {5, 1, 3},      {4, 1, 64},
      {100, 1, 300}, {33, 1, 1000},  {257, 1, 15},   {3, 1, 17},    {1, 1500, 700}, {1200, 1, 900},
      {1, 40, 1200}, {999, 1, 300},
  };
  return with_variants(shapes);
}

class GemvPerIsa : public ::testing::TestWithParam<Isa> {};

TEST_P(GemvPerIsa, IntegerInputsMatchReferenceExactly) {
  ScopedIsa isa(GetParam());
  Rng rng(21);
  for (int threads : {1, 2}) {
    ScopedNumThreads nt(threads);
    for (const Case& cs : integer_cases()) {
      Operands o = make_operands(cs, rng, true);
      std::vector<float> want = o.c;
      gemm_reference<float>(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, want.data());
      ASSERT_TRUE(sgemv_if_vector(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, o.c.data(), {}))
          << describe(cs);
      ASSERT_TRUE(exactly_equal(o.c, want, o.shape.ldc)) << describe(cs) << ", " << threads << " threads";
    }
  }
}

// Random floats in [-1, 1), within the summation bound of gemm_cases.h (gamma_K for any summation order).
TEST_P(GemvPerIsa, RandomFloatsWithinSummationBound) {
  ScopedIsa isa(GetParam());
  Rng rng(22);
  // AlexNet's fc6 is 1 x 4096 x 9216 with B^T; a quarter of it keeps the double references cheap and is still
  // threaded. Then the axpy form, an SE conv (n == 1), both transposes, and one long dot product.
  for (Case cs : {Case{1, 1024, 4608, false, true}, Case{1, 777, 1000, true, false, 2, 1.5f, 0.25f},
                  Case{48, 1, 1152}, Case{300, 1, 777, true, true, 5, -1.0f, 1.0f}, Case{1, 1, 5000}}) {
    Operands o = make_operands(cs, rng, false);
    for (int threads : {1, 2}) {
      ScopedNumThreads nt(threads);
      std::vector<float> got = o.c;
      ASSERT_TRUE(sgemv_if_vector(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, got.data(), {})) << describe(cs);
      ASSERT_TRUE(within_summation_bound(cs, o, got)) << threads << " threads";
    }
  }
}

// Row and column bias, a residual (with its own leading dimension) and ReLU after alpha*AB + beta*C, on integer
// inputs (exact). For m == 1 the row bias has one entry shared by every output, for n == 1 the column bias does.
TEST_P(GemvPerIsa, EpilogueBiasAndReluExact) {
  ScopedIsa isa(GetParam());
  Rng rng(23);
  for (int threads : {1, 2}) {
    ScopedNumThreads nt(threads);
    for (Case cs : {Case{1, 33, 9, false, true, 1, 1.0f, 0.0f, true}, Case{129, 1, 513, true, true, 0, 2.0f, 0.5f},
                    Case{1, 1500, 700, true, false, 2}, Case{1200, 1, 900}, Case{1, 1, 7, false, false, 0, 1.0f, 1.0f}}) {
      for (int mode = 0; mode < 8; ++mode) {
        Operands o = make_operands(cs, rng, true);
        std::vector<float> row_bias(cs.m), col_bias(cs.n);
        for (float& v : row_bias) v = float(rng.uniform_int(9) - 4);
        for (float& v : col_bias) v = float(rng.uniform_int(9) - 4);
        const int64_t ldr = cs.n + 5;
        std::vector<float> residual(static_cast<size_t>(cs.m * ldr));
        for (float& v : residual) v = float(rng.uniform_int(9) - 4);
        GemmEpilogue ep;
        if (mode & 1) ep.row_bias = row_bias.data();
        if (mode & 2) ep.col_bias = col_bias.data();
        if (mode & 4) {
          ep.residual = residual.data();
          ep.ldr = ldr;
        }
        ep.activation = mode % 4 == 0 || mode % 4 == 3 ? GemmActivation::Relu : GemmActivation::None;
        std::vector<float> want = o.c;
        gemm_reference<float>(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, want.data());
        for (int64_t i = 0; i < cs.m; ++i)
          for (int64_t j = 0; j < cs.n; ++j) {
            float& w = want[i * o.shape.ldc + j];
            if (ep.row_bias) w += row_bias[i];
            if (ep.col_bias) w += col_bias[j];
            if (ep.residual) w += residual[i * ldr + j];
            if (ep.activation == GemmActivation::Relu && w < 0) w = 0;
          }
        ASSERT_TRUE(sgemv_if_vector(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, o.c.data(), ep));
        ASSERT_TRUE(exactly_equal(o.c, want, o.shape.ldc)) << describe(cs) << " epilogue mode " << mode;
      }
    }
  }
}

// ReLU keeps a NaN (as torch.relu and the GEMM epilogue), and a NaN or infinity in an operand reaches exactly
// the outputs whose sums contain it.
TEST_P(GemvPerIsa, NonFiniteOperandsPropagateLikeTheReference) {
  ScopedIsa isa(GetParam());
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  const int64_t k = 37, n = 21;
  std::vector<float> x(k, 1.0f), w(static_cast<size_t>(n * k), -1.0f);  // W [n, k]: every sum is -37
  w[3 * k + 20] = nan;
  w[7 * k + 36] = inf;
  std::vector<float> c(n, kSentinel);
  const GemmShape s{1, n, k, false, true, k, k, n};
  ASSERT_TRUE(sgemv_if_vector(s, 1.0f, x.data(), w.data(), 0.0f, c.data(), {.activation = GemmActivation::Relu}));
  for (int64_t j = 0; j < n; ++j) {
    if (j == 3) EXPECT_TRUE(std::isnan(c[j]));
    else if (j == 7) EXPECT_EQ(c[j], inf);
    else EXPECT_EQ(c[j], 0.0f) << j;
  }
}

// n == 1 on a packed A (sgemm_packed_a -> sgemv_packed_panels, an inference-only model's 1x1 conv on a pooled
// vector): exactly the reference on integers, for rows below, at and past a panel (AVX-512's 14, AVX2's 6), K
// across several K blocks, both B layouts (a strided column and a contiguous row), padding, alpha / beta, the
// whole epilogue, and sizes past the threading threshold on two threads.
TEST_P(GemvPerIsa, PackedPanelsMatchReferenceExactly) {
  ScopedIsa isa(GetParam());
  Rng rng(25);
  for (int threads : {1, 2}) {
    ScopedNumThreads nt(threads);
    for (Case cs : {Case{1, 1, 1}, Case{5, 1, 3}, Case{6, 1, 7}, Case{13, 1, 40}, Case{14, 1, 33},
                    Case{15, 1, 129, true, false, 3}, Case{29, 1, 600, false, true, 1, 2.0f, 0.5f},
                    Case{240, 1, 960, false, true}, Case{168, 1, 672}, Case{999, 1, 300, true, true, 2},
                    Case{100, 1, 1200, false, false, 0, 1.0f, 1.0f}}) {
      for (int mode = 0; mode < 4; ++mode) {
        Operands o = make_operands(cs, rng, true);
        const PackedA packed = pack_a({.m = cs.m, .k = cs.k, .trans_a = cs.trans_a, .lda = o.shape.lda}, o.a.data());
        std::vector<float> row_bias(cs.m), residual(static_cast<size_t>(cs.m * 3));
        for (float& v : row_bias) v = float(rng.uniform_int(9) - 4);
        for (float& v : residual) v = float(rng.uniform_int(9) - 4);
        GemmEpilogue ep;
        if (mode & 1) ep.row_bias = row_bias.data();
        if (mode & 2) ep.residual = residual.data(), ep.ldr = 3;
        ep.activation = mode == 1 || mode == 3 ? GemmActivation::Relu : GemmActivation::None;
        std::vector<float> want = o.c;
        gemm_reference<float>(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, want.data());
        for (int64_t i = 0; i < cs.m; ++i) {
          float& w = want[i * o.shape.ldc];
          if (ep.row_bias) w += row_bias[i];
          if (ep.residual) w += residual[i * 3];
          if (ep.activation == GemmActivation::Relu && w < 0) w = 0;
        }
        sgemm_packed_a(packed, {.n = 1, .trans_b = cs.trans_b, .ldb = o.shape.ldb, .ldc = o.shape.ldc}, cs.alpha,
                       o.b.data(), cs.beta, o.c.data(), ep);
        ASSERT_TRUE(exactly_equal(o.c, want, o.shape.ldc))
            << describe(cs) << ", epilogue mode " << mode << ", " << threads << " threads";
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Isas, GemvPerIsa, ::testing::ValuesIn(supported_isas()),
                         [](const ::testing::TestParamInfo<Isa>& info) { return std::string(isa_name(info.param)); });

// Not a vector problem, or one sgemm must reject in its own words: false, and C untouched.
TEST(Gemv, DeclinesWhatIsNotAWellFormedVectorProblem) {
  std::vector<float> buf(64, 1.0f);
  const float* p = buf.data();
  std::vector<float> c(16, kSentinel);
  const GemmEpilogue none{};
  EXPECT_FALSE(sgemv_if_vector(GemmShape{2, 2, 2, false, false, 2, 2, 2}, 1.0f, p, p, 0.0f, c.data(), none));
  EXPECT_FALSE(sgemv_if_vector(GemmShape{0, 3, 2, false, false, 2, 3, 3}, 1.0f, p, p, 0.0f, c.data(), none));
  EXPECT_FALSE(sgemv_if_vector(GemmShape{1, 3, 0, false, false, 1, 3, 3}, 1.0f, p, p, 0.0f, c.data(), none));
  EXPECT_FALSE(sgemv_if_vector(GemmShape{-1, 1, 2, false, false, 2, 1, 1}, 1.0f, p, p, 0.0f, c.data(), none));
  EXPECT_FALSE(sgemv_if_vector(GemmShape{1, 3, 4, false, false, 4, 2, 3}, 1.0f, p, p, 0.0f, c.data(), none));  // ldb
  EXPECT_FALSE(sgemv_if_vector(GemmShape{3, 1, 4, false, false, 3, 1, 1}, 1.0f, p, p, 0.0f, c.data(), none));  // lda
  EXPECT_FALSE(sgemv_if_vector(GemmShape{1, 3, 4, false, false, 4, 3, 2}, 1.0f, p, p, 0.0f, c.data(), none));  // ldc
  EXPECT_FALSE(sgemv_if_vector(GemmShape{1, 3, 4, false, false, 4, 3, 3}, 1.0f, nullptr, p, 0.0f, c.data(), none));
  EXPECT_FALSE(sgemv_if_vector(GemmShape{3, 1, 4, false, false, 4, 1, 1}, 1.0f, p, p, 0.0f, nullptr, none));
  EXPECT_EQ(c, std::vector<float>(16, kSentinel));
}

// sgemm's own vector cases agree with the GEMV: whether or not sgemm routes them here, the two paths give the
// same result on integer inputs.
TEST(Gemv, AgreesWithSgemm) {
  Rng rng(24);
  for (const Case& cs : integer_cases()) {
    Operands o = make_operands(cs, rng, true);
    std::vector<float> via_gemm = o.c;
    sgemm(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, via_gemm.data());
    ASSERT_TRUE(sgemv_if_vector(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, o.c.data(), {}));
    ASSERT_TRUE(exactly_equal(o.c, via_gemm, o.shape.ldc)) << describe(cs);
  }
}

}  // namespace
}  // namespace omniloc::kernels
