// SGEMM: every ISA kernel against gemm_reference. On small-integer inputs (values in -4..4, alpha 2, beta 0.5)
// every product and partial sum is exactly representable in float, so whatever order a kernel sums in, the
// result must EQUAL the reference bit for bit. Random floats are checked against a double reference within the
// classical summation bound.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <utility>
#include <limits>
#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm.h"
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

// The awkward shapes: 1x1x1; one less, equal and one more than each kernel's tile (scalar 4x8, AVX2 6x16,
// AVX-512 14x32); K = 1; K beyond the K block (256 / 384); M beyond the M block; N beyond the N block; sizes
// large enough to be threaded (>= 2^21 multiply-adds), split along N and along M; one A block met by several
// B column blocks over two K blocks on every kernel (40 x 3000 x 1100: A packed once, all of K); at least 1024
// columns (40 x 3000 x 1100) or rows (2100 x 20 x 64) per thread on two threads, each thread packing what it
// needs itself; a narrowing product with M > N and N wide enough to share (300 x 256 x 400: a pre-packed A
// splits it along M).
std::vector<Case> integer_cases() {
  std::vector<Case> shapes = {
      {1, 1, 1},      {3, 7, 2},      {4, 8, 4},     {5, 9, 1},     {5, 15, 3},     {6, 16, 6},
      {7, 17, 5},     {13, 31, 7},    {14, 32, 8},   {15, 33, 9},   {28, 64, 1},    {29, 65, 385},
      {17, 33, 65},   {100, 1, 300},  {1, 100, 300}, {400, 70, 100}, {3, 4100, 5},  {257, 129, 513},
      {130, 2000, 9}, {2000, 13, 90}, {40, 3000, 1100}, {2100, 20, 64}, {300, 256, 400},
  };
  return with_variants(shapes);
}

class GemmPerIsa : public ::testing::TestWithParam<Isa> {};

TEST_P(GemmPerIsa, IntegerInputsMatchReferenceExactly) {
  ScopedIsa isa(GetParam());
  Rng rng(11);
  for (int threads : {1, 2}) {
    ScopedNumThreads nt(threads);
    for (const Case& cs : integer_cases()) {
      Operands o = make_operands(cs, rng, true);
      std::vector<float> want = o.c;
      gemm_reference<float>(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, want.data());
      sgemm(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, o.c.data());
      ASSERT_TRUE(exactly_equal(o.c, want, o.shape.ldc)) << describe(cs) << ", " << threads << " threads";
    }
  }
}

// Random floats in [-1, 1), within the summation bound of gemm_cases.h (gamma_K for any summation order).
TEST_P(GemmPerIsa, RandomFloatsWithinSummationBound) {
  ScopedIsa isa(GetParam());
  Rng rng(12);
  for (int threads : {1, 2}) {
    ScopedNumThreads nt(threads);
    for (Case cs : {Case{37, 45, 29}, Case{129, 257, 777, true, false, 2, 1.5f, 0.25f},
                    Case{300, 200, 400, false, true, 0, 1.0f, 1.0f}, Case{64, 1000, 96}}) {
      Operands o = make_operands(cs, rng, false);
      std::vector<float> got = o.c;
      sgemm(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, got.data());
      ASSERT_TRUE(within_summation_bound(cs, o, got)) << threads << " threads";
    }
  }
}

// Bias per row or column, a residual matrix and relu, applied after alpha*AB + beta*C: integer inputs, so exact.
TEST_P(GemmPerIsa, EpilogueBiasAndReluExact) {
  ScopedIsa isa(GetParam());
  Rng rng(13);
  for (int threads : {1, 2}) {
    ScopedNumThreads nt(threads);
    for (Case cs : {Case{15, 33, 9, false, false, 1, 1.0f, 0.0f, true}, Case{257, 129, 513, true, true, 0, 2.0f, 0.5f},
                    Case{5, 7, 0, false, false, 0, 1.0f, 0.5f}, Case{130, 2000, 9}}) {
      for (int mode = 0; mode < 8; ++mode) {
        Operands o = make_operands(cs, rng, true);
        std::vector<float> row_bias(cs.m), col_bias(cs.n);
        for (float& v : row_bias) v = float(rng.uniform_int(9) - 4);
        for (float& v : col_bias) v = float(rng.uniform_int(9) - 4);
        // A residual with its own leading dimension (wider than N), so its indexing is checked too.
        const int64_t ldr = cs.n + 3;
        std::vector<float> residual(static_cast<size_t>(cs.m * ldr));
        for (float& v : residual) v = float(rng.uniform_int(9) - 4);
        GemmEpilogue ep;
        if (mode & 1) ep.row_bias = row_bias.data();
        if (mode & 2) ep.col_bias = col_bias.data();
        if (mode & 4) {
          ep.residual = residual.data();
          ep.ldr = ldr;
        }
        ep.activation = (mode & 3) == 0 || (mode & 3) == 3 ? GemmActivation::Relu : GemmActivation::None;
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
        sgemm(o.shape, cs.alpha, o.a.data(), o.b.data(), cs.beta, o.c.data(), ep);
        ASSERT_TRUE(exactly_equal(o.c, want, o.shape.ldc)) << describe(cs) << " epilogue mode " << mode;
      }
    }
  }
}

// Pre-packed A: the same integer cases through pack_a + sgemm_packed_a, with and without an epilogue.
TEST_P(GemmPerIsa, PackedAMatchesReferenceExactly) {
  ScopedIsa isa(GetParam());
  Rng rng(14);
  for (int threads : {1, 2}) {
    ScopedNumThreads nt(threads);
    for (const Case& cs : integer_cases()) {
      Operands o = make_operands(cs, rng, true);
      const GemmShape& s = o.shape;
      std::vector<float> bias(cs.m);
      for (float& v : bias) v = float(rng.uniform_int(9) - 4);
      const bool with_epilogue = cs.trans_b;
      std::vector<float> want = o.c;
      gemm_reference<float>(s, cs.alpha, o.a.data(), o.b.data(), cs.beta, want.data());
      if (with_epilogue)
        for (int64_t i = 0; i < cs.m; ++i)
          for (int64_t j = 0; j < cs.n; ++j) want[i * s.ldc + j] = std::max(0.0f, want[i * s.ldc + j] + bias[i]);
      const PackedA packed = pack_a({.m = cs.m, .k = cs.k, .trans_a = cs.trans_a, .lda = s.lda}, o.a.data());
      EXPECT_EQ(packed.isa(), GetParam());
      GemmEpilogue ep;
      if (with_epilogue) ep = {.row_bias = bias.data(), .activation = GemmActivation::Relu};
      sgemm_packed_a(packed, {.n = cs.n, .trans_b = cs.trans_b, .ldb = s.ldb, .ldc = s.ldc}, cs.alpha, o.b.data(),
                     cs.beta, o.c.data(), ep);
      ASSERT_TRUE(exactly_equal(o.c, want, s.ldc)) << describe(cs) << ", packed, " << threads << " threads";
    }
  }
}

// Rows of a pre-packed product, range by range (the Winograd driver's output-channel split): the ranges
// together give exactly the whole product, the row bias and residual addressed by absolute row.
TEST_P(GemmPerIsa, PackedARowRangesMatchReferenceExactly) {
  ScopedIsa isa(GetParam());
  Rng rng(15);
  for (const Case& cs : integer_cases()) {
    Operands o = make_operands(cs, rng, true);
    const GemmShape& s = o.shape;
    std::vector<float> bias(cs.m), residual(static_cast<size_t>(cs.m * cs.n));
    for (float& v : bias) v = float(rng.uniform_int(9) - 4);
    for (float& v : residual) v = float(rng.uniform_int(9) - 4);
    std::vector<float> want = o.c;
    gemm_reference<float>(s, cs.alpha, o.a.data(), o.b.data(), cs.beta, want.data());
    for (int64_t i = 0; i < cs.m; ++i)
      for (int64_t j = 0; j < cs.n; ++j)
        want[i * s.ldc + j] = std::max(0.0f, want[i * s.ldc + j] + bias[i] + residual[i * cs.n + j]);
    const PackedA packed = pack_a({.m = cs.m, .k = cs.k, .trans_a = cs.trans_a, .lda = s.lda}, o.a.data());
    const int64_t mr = packed_a_row_panel(packed), panels = (cs.m + mr - 1) / mr;
    const GemmEpilogue ep{.row_bias = bias.data(), .residual = residual.data(), .ldr = cs.n,
                          .activation = GemmActivation::Relu};
    // Three ranges (the first and last may be empty), cut at whole panels.
    const int64_t cut1 = std::min(cs.m, panels / 3 * mr), cut2 = std::min(cs.m, 2 * panels / 3 * mr);
    for (auto [lo, hi] : {std::pair{int64_t(0), cut1}, std::pair{cut1, cut2}, std::pair{cut2, cs.m}})
      sgemm_packed_a_rows(packed, lo, hi, {.n = cs.n, .trans_b = cs.trans_b, .ldb = s.ldb, .ldc = s.ldc}, cs.alpha,
                          o.b.data(), cs.beta, o.c.data(), ep);
    ASSERT_TRUE(exactly_equal(o.c, want, s.ldc)) << describe(cs) << ", rows in ranges cut at " << cut1 << ", " << cut2;
  }
}

// Packed into the caller's buffer (the training path's transient packs): the same products exactly, on 1 and 2
// threads (the packing itself runs panel by panel in parallel for large A).
TEST_P(GemmPerIsa, PackedIntoCallerBufferMatchesReferenceExactly) {
  ScopedIsa isa(GetParam());
  Rng rng(16);
  // Plus two As large enough to be packed in parallel (>= 2^18 floats), one of them in three K blocks.
  std::vector<Case> cases = integer_cases();
  cases.push_back(Case{600, 40, 700});
  cases.push_back(Case{300, 20, 2100, true, false});
  for (int threads : {1, 2}) {
    ScopedNumThreads nt(threads);
    for (const Case& cs : cases) {
      Operands o = make_operands(cs, rng, true);
      const GemmShape& s = o.shape;
      std::vector<float> want = o.c;
      gemm_reference<float>(s, cs.alpha, o.a.data(), o.b.data(), cs.beta, want.data());
      const PackAShape shape{.m = cs.m, .k = cs.k, .trans_a = cs.trans_a, .lda = s.lda};
      std::vector<float> buffer(static_cast<size_t>(pack_a_floats(shape)));
      const PackedA packed = pack_a_into(shape, o.a.data(), buffer.data(), static_cast<int64_t>(buffer.size()));
      sgemm_packed_a(packed, {.n = cs.n, .trans_b = cs.trans_b, .ldb = s.ldb, .ldc = s.ldc}, cs.alpha, o.b.data(),
                     cs.beta, o.c.data());
      ASSERT_TRUE(exactly_equal(o.c, want, s.ldc)) << describe(cs) << ", packed into a buffer, " << threads << " threads";
      EXPECT_THROW(pack_a_into(shape, o.a.data(), buffer.data(), static_cast<int64_t>(buffer.size()) - 1),
                   std::invalid_argument);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Isas, GemmPerIsa, ::testing::ValuesIn(supported_isas()),
                         [](const ::testing::TestParamInfo<Isa>& info) { return std::string(isa_name(info.param)); });

// A PackedA keeps the ISA it was packed for: still right after the active ISA changes.
TEST(Gemm, PackedAUsesItsOwnIsaAfterSwitching) {
  Rng rng(15);
  Operands o = make_operands(Case{45, 70, 400}, rng, true);
  const GemmShape& s = o.shape;
  std::vector<float> want = o.c;
  gemm_reference<float>(s, 1.0f, o.a.data(), o.b.data(), 0.0f, want.data());
  PackedA packed;
  {
    ScopedIsa isa(best_supported_isa());
    packed = pack_a({.m = s.m, .k = s.k, .lda = s.lda}, o.a.data());
  }
  ScopedIsa isa(Isa::Scalar);
  sgemm_packed_a(packed, {.n = s.n, .ldb = s.ldb, .ldc = s.ldc}, 1.0f, o.b.data(), 0.0f, o.c.data());
  EXPECT_TRUE(exactly_equal(o.c, want, s.ldc));
}

// Callers may run sgemm per batch item inside their own parallel loop: it must run serially there and agree.
TEST(Gemm, InsideCallersParallelRegion) {
  Rng rng(16);
  ScopedNumThreads nt(2);
  std::vector<Operands> batch;
  std::vector<std::vector<float>> want;
  for (int b = 0; b < 4; ++b) {
    batch.push_back(make_operands(Case{200, 150, 120}, rng, true));
    want.push_back(batch.back().c);
    gemm_reference<float>(batch[b].shape, 1.0f, batch[b].a.data(), batch[b].b.data(), 0.0f, want[b].data());
  }
#pragma omp parallel for num_threads(2)
  for (int b = 0; b < 4; ++b)
    sgemm(batch[b].shape, 1.0f, batch[b].a.data(), batch[b].b.data(), 0.0f, batch[b].c.data());
  for (int b = 0; b < 4; ++b) EXPECT_TRUE(exactly_equal(batch[b].c, want[b], batch[b].shape.ldc)) << b;
}

TEST(Gemm, ConvenienceOverloadAndZeroSizes) {
  const std::vector<float> a = {1, 2, 3, 4, 5, 6}, b = {1, 0, -1, 2, 1, 0};  // A 2x3, B 3x2
  std::vector<float> c(4, kSentinel);
  sgemm(2, 2, 3, a.data(), b.data(), c.data());
  EXPECT_EQ(c, (std::vector<float>{2, 4, 5, 10}));  // [1 2 3; 4 5 6] * [1 0; -1 2; 1 0]
  std::vector<float> untouched(4, kSentinel);
  sgemm(GemmShape{0, 2, 3, false, false, 3, 2, 2}, 1.0f, a.data(), b.data(), 0.0f, untouched.data());
  sgemm(GemmShape{2, 0, 3, false, false, 3, 1, 1}, 1.0f, a.data(), b.data(), 0.0f, untouched.data());
  EXPECT_EQ(untouched, std::vector<float>(4, kSentinel));
  // K = 0: the product is empty, C = beta * C.
  std::vector<float> c2 = {2, 4, 6, 8};
  sgemm(GemmShape{2, 2, 0, false, false, 1, 2, 2}, 1.0f, nullptr, nullptr, 0.5f, c2.data());
  EXPECT_EQ(c2, (std::vector<float>{1, 2, 3, 4}));
}

TEST(Gemm, BadArgumentsThrowWithContext) {
  std::vector<float> buf(64, 0.0f);
  const float* p = buf.data();
  EXPECT_THROW(sgemm(GemmShape{-1, 2, 2, false, false, 2, 2, 2}, 1.0f, p, p, 0.0f, buf.data()),
               std::invalid_argument);
  EXPECT_THROW(sgemm(GemmShape{2, 2, 3, false, false, 2, 2, 2}, 1.0f, p, p, 0.0f, buf.data()),
               std::invalid_argument);  // lda 2 < K 3
  EXPECT_THROW(sgemm(GemmShape{2, 3, 2, false, false, 2, 3, 2}, 1.0f, p, p, 0.0f, buf.data()),
               std::invalid_argument);  // ldc 2 < N 3
  EXPECT_THROW(sgemm(GemmShape{2, 2, 2, false, false, 2, 2, 2}, 1.0f, nullptr, p, 0.0f, buf.data()),
               std::invalid_argument);
  EXPECT_THROW(sgemm_packed_a(PackedA{}, {.n = 2, .ldb = 2, .ldc = 2}, 1.0f, p, 0.0f, buf.data()),
               std::invalid_argument);
  // Row ranges: past M, reversed, or not starting at a panel boundary.
  const PackedA a = pack_a({.m = 4, .k = 2, .lda = 2}, p);
  EXPECT_THROW(sgemm_packed_a_rows(a, 0, 5, {.n = 2, .ldb = 2, .ldc = 2}, 1.0f, p, 0.0f, buf.data()),
               std::invalid_argument);
  EXPECT_THROW(sgemm_packed_a_rows(a, 2, 1, {.n = 2, .ldb = 2, .ldc = 2}, 1.0f, p, 0.0f, buf.data()),
               std::invalid_argument);
  if (packed_a_row_panel(a) > 1) {
    EXPECT_THROW(sgemm_packed_a_rows(a, 1, 4, {.n = 2, .ldb = 2, .ldc = 2}, 1.0f, p, 0.0f, buf.data()),
                 std::invalid_argument);
  }
  try {
    sgemm(GemmShape{2, 2, 3, false, false, 2, 3, 2}, 1.0f, p, p, 0.0f, buf.data());
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("leading dimension of A"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace omniloc::kernels
