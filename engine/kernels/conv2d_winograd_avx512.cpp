// The Winograd transforms (conv2d_winograd_impl.h) compiled with the AVX-512 flags.
#include "engine/kernels/conv2d_winograd_impl.h"

namespace omniloc::kernels {
WinogradTransforms winograd_transforms_avx512() {
  return {winograd_detail::input_transform,   winograd_detail::output_transform,
          winograd_detail::input_transform4,  winograd_detail::output_transform4,
          winograd_detail::input_transform25, winograd_detail::output_transform25,
          winograd_detail::weight_transform};
}
}  // namespace omniloc::kernels
