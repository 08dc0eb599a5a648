#include <gtest/gtest.h>

#include <cmath>

#include "engine/autograd.h"
#include "engine/random.h"
#include "engine/tensor.h"

namespace omniloc {

TEST(Tensor, StorageIsAlignedTo64Bytes) {
  for (int64_t n : {1, 3, 17, 1000, 123457}) {
    Tensor t = Tensor::empty({n});
    EXPECT_EQ(reinterpret_cast<uintptr_t>(t.data()) % 64, 0u) << n;
  }
}

TEST(Tensor, ShapesStridesAndElementAccess) {
  Tensor t = Tensor::zeros({2, 3, 4});
  EXPECT_EQ(t.numel(), 24);
  EXPECT_EQ(t.strides(), (Shape{12, 4, 1}));
  t.at({1, 2, 3}) = 5.0f;
  EXPECT_EQ(t.data()[23], 5.0f);
  EXPECT_TRUE(t.is_contiguous());
  Tensor v = t.view({6, 4});
  EXPECT_EQ(v.at({5, 3}), 5.0f);
  EXPECT_THROW(t.view({5, 5}), std::invalid_argument);
}

TEST(Tensor, NonContiguousToVectorFollowsStrides) {
  Tensor t = Tensor::from_vector({2, 3}, {0, 1, 2, 3, 4, 5});
  // The transpose as a strided view.
  Tensor tr = Tensor::make(t.storage(), 0, {3, 2}, {1, 3});
  EXPECT_FALSE(tr.is_contiguous());
  EXPECT_EQ(tr.to_vector(), (std::vector<float>{0, 3, 1, 4, 2, 5}));
  EXPECT_EQ(tr.clone().to_vector(), (std::vector<float>{0, 3, 1, 4, 2, 5}));
}

TEST(Rng, SameSeedSameStream) {
  Rng a(42), b(42), c(43);
  for (int i = 0; i < 100; ++i) {
    const uint64_t x = a.next_u64();
    EXPECT_EQ(x, b.next_u64());
    (void)c;
  }
  Rng d(7);
  double sum = 0, sq = 0;
  const int n = 200000;
  for (int i = 0; i < n; ++i) {
    const double v = d.normal();
    sum += v;
    sq += v * v;
  }
  // Standard normal: mean 0 and variance 1 within 5 standard errors.
  EXPECT_NEAR(sum / n, 0.0, 5.0 / std::sqrt(n));
  EXPECT_NEAR(sq / n, 1.0, 5.0 * std::sqrt(2.0 / n));
}

TEST(Autograd, AccumulateGradAddsIntoExistingGradient) {
  Tensor w = Tensor::zeros({3}).set_requires_grad(true);
  accumulate_grad(w, Tensor::from_vector({3}, {1, 2, 3}));
  accumulate_grad(w, Tensor::from_vector({3}, {1, 1, 1}));
  EXPECT_EQ(w.grad().to_vector(), (std::vector<float>{2, 3, 4}));
}

TEST(Autograd, NoGradGuardRecordsNothing) {
  Tensor w = Tensor::zeros({3}).set_requires_grad(true);
  {
    NoGradGuard guard;
    EXPECT_FALSE(any_requires_grad({&w}));
  }
  EXPECT_TRUE(any_requires_grad({&w}));
}

}  // namespace omniloc
