// SiLU fused into the convolution stores (ConvActivation::Silu) and the BF16 GEMM's store (GemmActivation::Silu)
// against the scalar reference, for every ISA the CPU has.
//
// The oracle is silu(v) = v / (1 + exp(-v)) in double on the exact pre-activation value: the inputs are small
// integers, so every convolution and GEMM sum (FP32 or BF16, any algorithm: Winograd's transforms are exact on
// them, see conv2d_winograd.h) is an exact integer and the only rounding left is the SiLU's. The vector SiLU
// (silu_simd.h) is the element-wise ops' polynomial exp and a division; the bound asserted, kUlpBound, is what
// the sweep below measures plus one ulp of headroom (the sweep's maximum is printed). Beyond the exp's clamp
// (v < -87.3) the reference underflows towards -0 and the vector form stays at about v * 1e-38: there the check
// is absolute, |difference| <= 1e-35.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_pointwise.h"
#include "engine/kernels/conv2d_reference.h"
#include "engine/kernels/conv2d_winograd.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/pointwise.h"
#include "engine/random.h"
#include "engine/threading.h"

namespace omniloc {
namespace {

using kernels::ConvActivation;
using kernels::ConvGeometry;
using kernels::Precision;

constexpr double kUlpBound = 4.0;

double silu_double(double v) { return v / (1.0 + std::exp(-v)); }

// |got - want| in units of the float spacing at want (the ulp of the correctly rounded result).
double ulp_error(float got, double want) {
  const float w = static_cast<float>(want);
  const double ulp = std::nextafter(std::fabs(w), INFINITY) - std::fabs(w);
  return std::fabs(double(got) - want) / ulp;
}

// Checks got[i] against silu(pre[i]) within the bound; returns the largest ulp error seen.
double expect_silu_of(const std::vector<float>& got, const std::vector<double>& pre, const std::string& what) {
  double worst = 0;
  int failures = 0;
  for (size_t i = 0; i < got.size(); ++i) {
    const double want = silu_double(pre[i]);
    if (pre[i] < -87.0) {
      if (std::fabs(double(got[i]) - want) > 1e-35 && failures++ < 5)
        ADD_FAILURE() << what << " at " << i << ": silu(" << pre[i] << ") = " << got[i] << ", want " << want;
      continue;
    }
    const double e = ulp_error(got[i], want);
    worst = std::max(worst, e);
    if (!(e <= kUlpBound) && failures++ < 5)
      ADD_FAILURE() << what << " at " << i << ": silu(" << pre[i] << ") = " << got[i] << ", want " << want << " ("
                    << e << " ulp)";
  }
  return worst;
}

// The vector SiLU on every lane of a dense sweep: through the direct pointwise kernel with one channel and weight 1
// (so its pre-activation is x itself), which must equal the element-wise op's vector kernel bit for bit (the same
// operations; every lane is a vector lane: the count is a multiple of every ISA's block) and stay within the ulp
// bound of the double reference.
TEST(SiluFused, VectorSiluEqualsTheElementwiseOpAndIsWithinTheUlpBoundOnEveryIsa) {
  const int64_t n = int64_t(1) << 18;
  std::vector<float> x(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) x[i] = -100.0f + 200.0f * static_cast<float>(i) / static_cast<float>(n);
  // (No -0.0: the kernel's accumulator starts at +0, so 0 + 1 * -0 is +0, as in the reference convolution.)
  const float special[] = {0.0f, 1e-30f, -1e-30f, 1.0f, -1.0f, -1.278464542761074f, 20.0f, -20.0f, 88.0f};
  std::memcpy(x.data(), special, sizeof special);
  std::vector<double> pre(x.begin(), x.end());
  const float one = 1.0f;
  for (kernels::Isa isa : kernels::supported_isas()) {
    kernels::ScopedIsa scoped(isa);
    std::vector<float> fused(x.size(), NAN), op(x.size(), NAN);
    kernels::pointwise_direct_forward({.batch = 1, .in_channels = 1, .out_channels = 1, .pixels = n, .x = x.data(),
                                       .w = &one, .bias = nullptr, .residual = nullptr, .y = fused.data(),
                                       .activation = ConvActivation::Silu});
    kernels::unary_forward(kernels::Unary::Silu, x.data(), op.data(), n);
    EXPECT_EQ(std::memcmp(fused.data(), op.data(), fused.size() * sizeof(float)), 0) << kernels::isa_name(isa);
    const double worst = expect_silu_of(fused, pre, kernels::isa_name(isa));
    std::printf("[ info     ] %s: vector SiLU within %.2f ulp of the double reference over [-87, 100]\n",
                kernels::isa_name(isa), worst);
  }
}

// The BF16 GEMM's store: C = silu(A x B + row bias), on the VDPBF16PS kernel (when the CPU has it) and the plain
// one, tile edges (MR 14, NR 32) and a K over one block, from a matrix and from a panel source.
class MatrixSource : public kernels::BPanelSource {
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

TEST(SiluFused, Bf16GemmStoreWithinTheUlpBoundOnEveryKernel) {
  struct Shape {
    int64_t m, n, k;
  };
  Rng rng(71);
  for (const Shape& s : {Shape{1, 1, 1}, Shape{13, 31, 3}, Shape{14, 32, 2}, Shape{15, 33, 5}, Shape{29, 65, 1030},
                         Shape{40, 100, 64}}) {
    std::vector<float> a(static_cast<size_t>(s.m * s.k)), b(static_cast<size_t>(s.k * s.n)), bias(s.m);
    for (auto* v : {&a, &b, &bias})
      for (float& e : *v) e = static_cast<float>(rng.uniform_int(7) - 3);
    std::vector<double> pre(static_cast<size_t>(s.m * s.n), 0.0);
    kernels::gemm_bf16_reference<double>(kernels::GemmShape{s.m, s.n, s.k, false, false, s.k, s.n, s.n}, 1.0,
                                         a.data(), b.data(), 0.0, pre.data());
    for (int64_t i = 0; i < s.m; ++i)
      for (int64_t j = 0; j < s.n; ++j) pre[i * s.n + j] += bias[i];
    for (kernels::Isa isa : kernels::supported_isas()) {
      kernels::ScopedIsa scoped(isa);
      const kernels::PackedA packed = kernels::pack_a({.m = s.m, .k = s.k, .trans_a = false, .lda = s.k}, a.data(),
                                                      Precision::Bf16);
      const kernels::GemmEpilogue ep{.row_bias = bias.data(), .activation = kernels::GemmActivation::Silu};
      for (bool source : {false, true}) {
        std::vector<float> c(pre.size(), NAN);
        if (source) {
          const MatrixSource src(b, s.n);
          kernels::sgemm_packed_a(packed, s.n, src, 1.0f, 0.0f, c.data(), s.n, ep);
        } else {
          kernels::sgemm_packed_a(packed, {.n = s.n, .trans_b = false, .ldb = s.n, .ldc = s.n}, 1.0f, b.data(), 0.0f,
                                  c.data(), ep);
        }
        expect_silu_of(c, pre, "bf16 gemm " + std::to_string(s.m) + "x" + std::to_string(s.n) + "x" +
                                   std::to_string(s.k) + " " + kernels::isa_name(isa) + (source ? " source" : ""));
      }
    }
  }
}

ConvGeometry geom(int64_t n, int64_t cin, int64_t h, int64_t w, int64_t cout, int64_t k, int64_t stride, int64_t pad,
                  int64_t groups = 1) {
  ConvGeometry g;
  g.batch = n, g.in_channels = cin, g.in_h = h, g.in_w = w, g.out_channels = cout;
  g.kernel_h = g.kernel_w = k;
  g.stride_h = g.stride_w = stride;
  g.pad_h = g.pad_w = pad;
  g.groups = groups;
  return g;
}

// Every inference algorithm an EfficientNetV2 SiLU layer can land on, through pack_conv_weights and
// conv2d_forward_packed in both packing precisions: the direct 1x1 (K <= 256) and the GEMM 1x1 (K 300), the
// im2col GEMM or the direct grouped kernel (3x3 stride 2 stems), Winograd (3x3 stride 1, odd output sizes: partial tiles and blocks),
// depthwise; with a residual too; one and two threads.
TEST(SiluFused, ConvInferencePathsWithinTheUlpBoundOfTheReference) {
  // The bound needs exact pre-activations: F(2x2) Winograd's on small integers (F(4x4) rounds them).
  const kernels::ScopedWinogradF4 f2_only(false);
  const std::vector<ConvGeometry> cases = {
      geom(1, 24, 5, 37, 40, 1, 1, 0),   geom(2, 300, 3, 11, 20, 1, 1, 0), geom(1, 3, 17, 33, 32, 3, 2, 1),
      geom(1, 3, 17, 33, 16, 3, 2, 1),  // a MobileNetV3-like stem: the direct grouped kernel
      geom(1, 16, 9, 13, 24, 3, 1, 1),   geom(1, 32, 20, 40, 32, 3, 1, 1), geom(2, 48, 7, 19, 48, 3, 1, 1, 48),
      geom(1, 20, 6, 10, 30, 3, 2, 1)};
  Rng rng(72);
  for (const ConvGeometry& g : cases) {
    const int64_t ny = g.batch * g.out_channels * g.out_h() * g.out_w();
    auto ints = [&](int64_t count) {
      std::vector<float> v(static_cast<size_t>(count));
      for (float& e : v) e = static_cast<float>(rng.uniform_int(7) - 3);
      return v;
    };
    const auto x = ints(g.batch * g.in_channels * g.in_h * g.in_w);
    const auto w = ints(g.out_channels * g.in_per_group() * g.kernel_area());
    const auto bias = ints(g.out_channels), res = ints(ny);
    std::vector<float> conv(static_cast<size_t>(ny));
    kernels::conv2d_forward_reference<float>(g, x.data(), w.data(), bias.data(), conv.data());
    for (bool with_res : {false, true}) {
      std::vector<double> pre(conv.begin(), conv.end());
      if (with_res)
        for (size_t i = 0; i < pre.size(); ++i) pre[i] += res[i];
      for (Precision precision : {Precision::Fp32, Precision::Bf16})
        for (kernels::Isa isa : kernels::supported_isas()) {
          kernels::ScopedIsa scoped(isa);
          kernels::ScopedPackingPrecision scoped_precision(precision);
          const kernels::PackedConvWeights packed = kernels::pack_conv_weights(g, w.data());
          for (int threads : {1, 2}) {
            ScopedNumThreads scoped_threads(threads);
            std::vector<float> y(static_cast<size_t>(ny), NAN);
            kernels::conv2d_forward_packed(g, x.data(), packed, w.data(), bias.data(), y.data(), ConvActivation::Silu,
                                           with_res ? res.data() : nullptr);
            expect_silu_of(y, pre,
                           g.to_string() + " " + kernels::conv_algorithm_name(packed.algorithm) + " " +
                               kernels::precision_name(precision) + " " + kernels::isa_name(isa) + " threads " +
                               std::to_string(threads) + (with_res ? " residual" : ""));
          }
        }
    }
  }
}

}  // namespace
}  // namespace omniloc
