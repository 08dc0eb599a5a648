#include "engine/kernels/distance.h"

#include "engine/kernels/cpu_features.h"

namespace omniloc::kernels {

double squared_distance_f64(const float* a, const float* b, int64_t n) {
  switch (active_isa()) {
    case Isa::Avx512: return distance_detail::squared_distance_avx512()(a, b, n);
    case Isa::Avx2: return distance_detail::squared_distance_avx2()(a, b, n);
    case Isa::Scalar: break;
  }
  return distance_detail::squared_distance_reference(a, b, n);
}

}  // namespace omniloc::kernels
