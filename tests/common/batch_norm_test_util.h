// Test helper for the layer tests: a BatchNorm2d with random, well-conditioned affine parameters and running
// statistics (so folding and eval-mode paths see something other than the identity).
#pragma once

#include "engine/random.h"
#include "engine/tensor.h"
#include "layers/batch_norm.h"

namespace omniloc::test {

inline void randomize_bn(BatchNorm2d& bn, Rng& rng) {
  bn.weight.copy_(Tensor::uniform({bn.channels()}, rng, 0.5f, 1.5f));
  bn.bias.copy_(Tensor::randn({bn.channels()}, rng, 0.0f, 0.2f));
  bn.running_mean.copy_(Tensor::randn({bn.channels()}, rng, 0.0f, 0.3f));
  bn.running_var.copy_(Tensor::uniform({bn.channels()}, rng, 0.3f, 2.0f));
}

}  // namespace omniloc::test
