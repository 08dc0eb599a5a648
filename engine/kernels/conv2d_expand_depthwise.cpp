// Dispatch and argument checks of the fused expansion + depthwise kernel (conv2d_expand_depthwise.h); the
// per-ISA instantiations live beside the depthwise kernels' (conv2d_depthwise*.cpp), whose vector types they use.
#include "engine/kernels/conv2d_expand_depthwise.h"

#include <stdexcept>
#include <string>

#include "engine/kernels/cpu_features.h"

namespace omniloc::kernels {

bool expand_depthwise_pays(const ConvGeometry& g) {
  return g.is_depthwise() && g.kernel_h == 3 && g.kernel_w == 3 &&
         g.in_channels * g.in_h * g.in_w * static_cast<int64_t>(sizeof(float)) >= kExpandDepthwiseMinBytes;
}

bool expand_depthwise_project_pays(const ConvGeometry& g) {
  return g.is_depthwise() && g.kernel_h == 3 && g.kernel_w == 3 &&
         g.in_channels * g.out_h() * g.out_w() * static_cast<int64_t>(sizeof(float)) >= kExpandDepthwiseProjectMinBytes;
}

void validate(const ExpandDepthwiseArgs& a) {
  a.depthwise.validate();
  if (!a.depthwise.is_depthwise())
    throw std::invalid_argument("expand_depthwise: not a depthwise convolution: " + a.depthwise.to_string());
  if (a.in_channels <= 0)
    throw std::invalid_argument("expand_depthwise: in_channels " + std::to_string(a.in_channels) +
                                " for " + a.depthwise.to_string());
  if (!a.x || !a.depthwise_weight || !a.y)
    throw std::invalid_argument("expand_depthwise: null input, weight or output for " + a.depthwise.to_string());
  if (!a.expand_weight && a.in_channels != a.depthwise.in_channels)
    throw std::invalid_argument("expand_depthwise: no expansion, but " + std::to_string(a.in_channels) +
                                " input channels for " + a.depthwise.to_string());
  if (a.project_weight && (a.out_channels <= 0 || a.depthwise.in_channels > kExpandDepthwiseMaxProjectK))
    throw std::invalid_argument("expand_depthwise: a projection to " + std::to_string(a.out_channels) +
                                " channels from " + std::to_string(a.depthwise.in_channels) + " (at most " +
                                std::to_string(kExpandDepthwiseMaxProjectK) + ") for " + a.depthwise.to_string());
  if (!a.project_weight && a.residual)
    throw std::invalid_argument("expand_depthwise: a residual without a projection for " + a.depthwise.to_string());
}

void expand_depthwise_forward(const ExpandDepthwiseArgs& a) {
  validate(a);
  switch (active_isa()) {
    case Isa::Avx512: expand_depthwise_avx512()(a); return;
    case Isa::Avx2: expand_depthwise_avx2()(a); return;
    case Isa::Scalar: break;
  }
  expand_depthwise_scalar()(a);
}

}  // namespace omniloc::kernels
