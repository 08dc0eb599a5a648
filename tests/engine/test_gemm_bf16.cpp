// BF16 GEMM (engine/kernels/gemm_bf16.h): the rounding against known bit patterns, then every micro-kernel
// (VDPBF16PS where the CPU has AVX512_BF16, and the plain loop) against gemm_bf16_reference. On small integers
// (-8..8) every bfloat16 operand is exact and every product and partial sum is exact in float (|sum| < 2^24),
// so any summation order must EQUAL the reference; random floats are checked against a double reference of the
// rounded operands within the classical FP32 summation bound.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/random.h"
#include "engine/threading.h"

namespace omniloc::kernels {
namespace {

TEST(Bf16Rounding, NearestEvenOnKnownBitPatterns) {
  EXPECT_EQ(float_to_bf16(1.0f), 0x3f80);
  EXPECT_EQ(float_to_bf16(-2.5f), 0xc020);
  EXPECT_EQ(float_to_bf16(1.0f + 0x1p-7f), 0x3f81);          // representable
  EXPECT_EQ(float_to_bf16(1.0f + 0x1p-8f), 0x3f80);          // halfway, to even (down)
  EXPECT_EQ(float_to_bf16(1.0f + 3 * 0x1p-8f), 0x3f82);      // halfway, to even (up)
  EXPECT_EQ(float_to_bf16(1.0f + 0x1p-8f + 0x1p-20f), 0x3f81);  // just above halfway: up
  EXPECT_EQ(float_to_bf16(std::numeric_limits<float>::infinity()), 0x7f80);
  EXPECT_TRUE(std::isnan(round_to_bf16(std::numeric_limits<float>::quiet_NaN())));
  EXPECT_EQ(round_to_bf16(0.1f), 0.10009765625f);  // 0x3dcd
}

// A GEMM through the packed-A path: the matrix form of sgemm_packed_a, or a BPanelSource reading the matrix.
class MatrixSource : public BPanelSource {
 public:
  MatrixSource(const std::vector<float>& b, int64_t ldb) : b_(b), ldb_(ldb) {}
  void pack(int64_t p0, int64_t kc, int64_t j0, int64_t cols, int nr, float* dst) const override {
    for (int64_t q = 0; q < cols; q += nr, dst += nr * kc)
      for (int64_t p = 0; p < kc; ++p)
        for (int j = 0; j < nr; ++j) dst[p * nr + j] = q + j < cols ? b_[(p0 + p) * ldb_ + j0 + q + j] : 0.0f;
  }

 private:
  const std::vector<float>& b_;
  int64_t ldb_;
};

struct Case {
  int64_t m, n, k;
  bool trans_a = false;
  bool epilogue = false;  // row bias + residual + ReLU, beta 1
  bool source = false;    // B through a BPanelSource
};

std::string describe(const Case& c) {
  return std::to_string(c.m) + "x" + std::to_string(c.n) + "x" + std::to_string(c.k) + (c.trans_a ? " At" : "") +
         (c.epilogue ? " bias+residual+relu beta 1" : "") + (c.source ? " source" : "");
}

// Runs one case on `isa`'s kernel (the ISA active when A is packed) and returns C; `want` gets the reference.
std::vector<float> run_case(const Case& cs, bool integers, Rng& rng, std::vector<double>& want, double& bound) {
  auto value = [&] { return integers ? float(rng.uniform_int(17) - 8) : rng.uniform(-1.0f, 1.0f); };
  std::vector<float> a(static_cast<size_t>(cs.m * cs.k)), b(static_cast<size_t>(cs.k * cs.n)),
      c(static_cast<size_t>(cs.m * cs.n)), bias(static_cast<size_t>(cs.m)), res(c.size());
  for (auto* v : {&a, &b, &c, &bias, &res})
    for (float& x : *v) x = value();
  const int64_t lda = cs.trans_a ? cs.m : cs.k;
  const GemmShape shape{cs.m, cs.n, cs.k, cs.trans_a, false, lda, cs.n, cs.n};
  const float alpha = integers ? 2.0f : 1.0f, beta = cs.epilogue ? 1.0f : 0.0f;
  want.assign(c.begin(), c.end());
  gemm_bf16_reference<double>(shape, alpha, a.data(), b.data(), beta, want.data());
  bound = 0;
  for (int64_t i = 0; i < cs.m; ++i)
    for (int64_t j = 0; j < cs.n; ++j) {
      double abs_sum = 0;
      for (int64_t p = 0; p < cs.k; ++p)
        abs_sum += std::abs(double(round_to_bf16(cs.trans_a ? a[p * lda + i] : a[i * lda + p])) *
                            round_to_bf16(b[p * cs.n + j]));
      bound = std::max(bound, abs_sum);
      double& w = want[i * cs.n + j];
      if (cs.epilogue) w = std::max(0.0, w + bias[i] + res[i * cs.n + j]);
    }
  GemmEpilogue ep;
  if (cs.epilogue) {
    ep.row_bias = bias.data();
    ep.residual = res.data();
    ep.ldr = cs.n;
    ep.activation = GemmActivation::Relu;
  }
  const PackedA packed = pack_a(PackAShape{cs.m, cs.k, cs.trans_a, lda}, a.data(), Precision::Bf16);
  EXPECT_EQ(packed.precision(), Precision::Bf16);
  if (cs.source) {
    const MatrixSource src(b, cs.n);
    sgemm_packed_a(packed, cs.n, src, alpha, beta, c.data(), cs.n, ep);
  } else {
    sgemm_packed_a(packed, PackedGemmShape{cs.n, false, cs.n, cs.n}, alpha, b.data(), beta, c.data(), ep);
  }
  return c;
}

// Tile edges (MR 14, NR 32), K = 1 and odd K (a zero-padded pair), K over one block (1024), M over one A block
// (364 rows at K 1024), threaded sizes (>= 2^24 multiply-adds) split along N and along M, and K = 0.
std::vector<Case> cases() {
  std::vector<Case> shapes = {{1, 1, 1},   {13, 31, 3},    {14, 32, 2},    {15, 33, 5},   {3, 70, 1},
                              {29, 65, 1025}, {400, 40, 1030}, {64, 4100, 72}, {300, 200, 300}, {2100, 64, 200},
                              {5, 7, 0}};
  std::vector<Case> out;
  for (const Case& s : shapes) {
    out.push_back(s);
    Case t = s;
    t.trans_a = true;
    t.epilogue = true;
    out.push_back(t);
    t = s;
    t.source = true;
    t.epilogue = true;
    out.push_back(t);
  }
  return out;
}

// The ISAs whose BF16 kernel differs: AVX-512 (VDPBF16PS) when the CPU has AVX512_BF16, and always the plain loop.
std::vector<Isa> bf16_isas() {
  std::vector<Isa> isas = {Isa::Scalar};
  if (bf16_hardware()) isas.push_back(Isa::Avx512);
  return isas;
}

TEST(GemmBf16, IntegerInputsMatchTheReferenceExactlyOnEveryKernel) {
  for (Isa isa : bf16_isas()) {
    ScopedIsa scoped(isa);
    Rng rng(5);
    for (int threads : {1, 2}) {
      ScopedNumThreads nt(threads);
      for (const Case& cs : cases()) {
        std::vector<double> want;
        double bound = 0;
        const std::vector<float> got = run_case(cs, true, rng, want, bound);
        for (size_t i = 0; i < got.size(); ++i)
          ASSERT_EQ(double(got[i]), want[i]) << describe(cs) << " at " << i << ", " << isa_name(isa) << ", "
                                             << threads << " threads";
      }
    }
  }
}

// Random floats: the FP32 accumulation of the (exact) bfloat16 products may round at every add, so
// |C - reference| <= (K + 2) * 2^-24 * max sum |a||b| (the standard bound, + 2 for alpha and the epilogue).
TEST(GemmBf16, RandomFloatsWithinTheSummationBoundOfTheRoundedReference) {
  for (Isa isa : bf16_isas()) {
    ScopedIsa scoped(isa);
    Rng rng(6);
    for (const Case& cs : cases()) {
      std::vector<double> want;
      double bound = 0;
      const std::vector<float> got = run_case(cs, false, rng, want, bound);
      const double tol = (cs.k + 2) * std::ldexp(1.0, -24) * std::max(bound, 1.0) + 4 * std::ldexp(1.0, -24);
      for (size_t i = 0; i < got.size(); ++i)
        ASSERT_NEAR(double(got[i]), want[i], tol) << describe(cs) << " at " << i << ", " << isa_name(isa);
    }
  }
}

// The process-wide switch pack_conv_weights reads: Fp32 unless set, restored by the scope.
TEST(GemmBf16, PackingPrecisionSwitchIsScoped) {
  EXPECT_EQ(packing_precision(), Precision::Fp32);
  {
    ScopedPackingPrecision p(Precision::Bf16);
    EXPECT_EQ(packing_precision(), Precision::Bf16);
  }
  EXPECT_EQ(packing_precision(), Precision::Fp32);
  EXPECT_STREQ(precision_name(Precision::Bf16), "bf16");
}

}  // namespace
}  // namespace omniloc::kernels
