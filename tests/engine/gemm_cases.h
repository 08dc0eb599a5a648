// What test_gemm.cpp and test_gemv.cpp share: a GEMM case (shape, transposes, leading-dimension padding,
// alpha/beta, NaN-filled C), its operands on small integers or random floats, the four layout/scalar variants
// each shape is run in, and the two checks (bit-exact on integers, the summation bound on floats).
//
// Integers in -4..4 keep every product and partial sum exactly representable in float (for K up to ~2^20 / 16),
// so any summation order must EQUAL gemm_reference; the padding past each row of C holds kSentinel and must
// survive untouched.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "engine/kernels/gemm.h"
#include "engine/random.h"

namespace omniloc::kernels::gemm_test {

inline constexpr float kSentinel = 777.25f;  // fills the padding past each row of C: must survive untouched

struct Case {
  int64_t m, n, k;
  bool trans_a = false, trans_b = false;
  int64_t pad = 0;  // added to every leading dimension
  float alpha = 1.0f, beta = 0.0f;
  bool nan_c = false;  // C starts as NaN (only meaningful with beta == 0: must not reach the result)
};

inline std::string describe(const Case& c) {
  return std::to_string(c.m) + "x" + std::to_string(c.n) + "x" + std::to_string(c.k) + (c.trans_a ? " At" : "") +
         (c.trans_b ? " Bt" : "") + " pad " + std::to_string(c.pad) + " alpha " + std::to_string(c.alpha) +
         " beta " + std::to_string(c.beta) + (c.nan_c ? " nanC" : "");
}

// Each shape as is; with A transposed, alpha 2, beta 0.5; with B transposed, padded leading dimensions and a NaN
// C under beta 0; and with both transposed, wide padding, alpha -1, beta 1.
inline std::vector<Case> with_variants(const std::vector<Case>& shapes) {
  std::vector<Case> out;
  for (const Case& s : shapes) {
    out.push_back(s);
    Case t = s;
    t.trans_a = true;
    t.alpha = 2.0f;
    t.beta = 0.5f;
    out.push_back(t);
    t = s;
    t.trans_b = true;
    t.pad = 3;
    t.nan_c = true;
    out.push_back(t);
    t = s;
    t.trans_a = t.trans_b = true;
    t.pad = 17;
    t.alpha = -1.0f;
    t.beta = 1.0f;
    out.push_back(t);
  }
  return out;
}

struct Operands {
  GemmShape shape;
  std::vector<float> a, b, c;
};

// A, B and C (padding of C = kSentinel) on integers in -4..4 or uniform floats in [-1, 1).
inline Operands make_operands(const Case& cs, Rng& rng, bool integers) {
  Operands o;
  GemmShape& s = o.shape;
  s = GemmShape{cs.m, cs.n, cs.k, cs.trans_a, cs.trans_b, 0, 0, 0};
  s.lda = (cs.trans_a ? cs.m : cs.k) + cs.pad;
  s.ldb = (cs.trans_b ? cs.k : cs.n) + cs.pad;
  s.ldc = cs.n + cs.pad;
  auto value = [&] { return integers ? float(rng.uniform_int(9) - 4) : rng.uniform(-1.0f, 1.0f); };
  o.a.resize(static_cast<size_t>((cs.trans_a ? cs.k : cs.m) * s.lda));
  o.b.resize(static_cast<size_t>((cs.trans_b ? cs.n : cs.k) * s.ldb));
  o.c.resize(static_cast<size_t>(cs.m * s.ldc));
  for (float& v : o.a) v = value();
  for (float& v : o.b) v = value();
  for (int64_t i = 0; i < cs.m; ++i)
    for (int64_t j = 0; j < s.ldc; ++j)
      o.c[i * s.ldc + j] = j >= cs.n ? kSentinel : cs.nan_c ? std::numeric_limits<float>::quiet_NaN() : value();
  return o;
}

// Exact comparison of the whole C buffer, padding included (NaN equals NaN); reports the first mismatch.
inline ::testing::AssertionResult exactly_equal(const std::vector<float>& got, const std::vector<float>& want,
                                                int64_t ldc) {
  for (size_t i = 0; i < got.size(); ++i) {
    const bool same = got[i] == want[i] || (std::isnan(got[i]) && std::isnan(want[i]));
    if (!same)
      return ::testing::AssertionFailure() << "C[" << i / ldc << "," << i % ldc << "] = " << got[i] << ", expected "
                                           << want[i];
  }
  return ::testing::AssertionSuccess();
}

// `got` (the float result for the operands o, whose c is C before the call) against a double reference:
// |C - C_exact| <= 2 * (K + 2) * eps_float * (sum_p |alpha a_ip b_pj| + |beta c_ij|), the textbook bound gamma_K
// for any summation order, doubled for the alpha/beta roundings.
inline ::testing::AssertionResult within_summation_bound(const Case& cs, const Operands& o,
                                                         const std::vector<float>& got) {
  const GemmShape& s = o.shape;
  const double eps = std::numeric_limits<float>::epsilon() / 2;
  std::vector<double> ad(o.a.begin(), o.a.end()), bd(o.b.begin(), o.b.end()), cd(o.c.begin(), o.c.end());
  std::vector<double> abs_a(ad.size()), abs_b(bd.size()), bound(cd.size(), 0.0);
  for (size_t i = 0; i < ad.size(); ++i) abs_a[i] = std::fabs(ad[i]);
  for (size_t i = 0; i < bd.size(); ++i) abs_b[i] = std::fabs(bd[i]);
  gemm_reference<double>(s, cs.alpha, ad.data(), bd.data(), cs.beta, cd.data());
  gemm_reference<double>(s, std::fabs(cs.alpha), abs_a.data(), abs_b.data(), 0.0, bound.data());
  for (int64_t i = 0; i < cs.m; ++i)
    for (int64_t j = 0; j < cs.n; ++j) {
      const size_t at = static_cast<size_t>(i * s.ldc + j);
      const double tol = 2.0 * (cs.k + 2) * eps * (bound[at] + std::fabs(cs.beta * o.c[at])) + 1e-30;
      if (!(std::fabs(got[at] - cd[at]) <= tol))
        return ::testing::AssertionFailure() << describe(cs) << " at " << i << "," << j << ": " << got[at]
                                             << " vs " << cd[at] << " (bound " << tol << ")";
    }
  return ::testing::AssertionSuccess();
}

}  // namespace omniloc::kernels::gemm_test
