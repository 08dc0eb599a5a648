// Folding an eval-mode BatchNorm into the convolution before it:
//   bn(conv(x)) = conv(x; W * scale[co], b * scale + shift)   with scale = gamma / sqrt(var + eps),
//                                                             shift = beta - mean * scale.
// The folded weights are computed once and cached; the owner calls invalidate() from on_mode_change()
// (train(), load_state_dict() and Module::weights_changed() all reach it).
// Folding is used only when nothing must be recorded for autograd (eval mode and no input or parameter that
// requires grad under grad mode); otherwise the two ops run as written, so gradients stay exact.
#pragma once

#include "layers/activation.h"
#include "layers/batch_norm.h"
#include "layers/conv2d.h"

namespace omniloc {

class ConvBnFold {
 public:
  // conv then bn, folded when allowed (see above), unfolded otherwise.
  Tensor forward(const Tensor& x, const Conv2d& conv, BatchNorm2d& bn);
  // relu(bn(conv(x))); when folded, the ReLU runs in the convolution's epilogue. The ReLU is reported to the
  // layer trace as `owner`'s, as apply_activation(ReLU, ., owner) would.
  Tensor forward_relu(const Tensor& x, const Conv2d& conv, BatchNorm2d& bn, const Module& owner);
  // relu(bn(conv(x)) + identity): a residual block's end, in the epilogue when folded, else in the BatchNorm
  // (BatchNorm2d::forward_add_relu) while the identity needs no folded path (the sum is not reported
  // to the trace, as ops::add is not; the ReLU is, as `owner`'s).
  Tensor forward_add_relu(const Tensor& x, const Conv2d& conv, BatchNorm2d& bn, const Tensor& identity,
                          const Module& owner);
  // act(bn(conv(x)) + identity) for act ReLU, Hardswish, SiLU or None and identity optional (undefined: none):
  // in the convolution's store when folded (a MobileNetV3 block's expansion with its Hardswish, its projection with
  // the block's sum), else as separate ops. The activation is reported to the trace as `owner`'s.
  Tensor forward_fused(const Tensor& x, const Conv2d& conv, BatchNorm2d& bn, Activation activation,
                       const Tensor& identity, const Module& owner);
  // Whether forward_fused can put `activation` in the convolution's store.
  static bool fusable(Activation activation);
  // The folded weight [Cout, Cin/G, kh, kw] and bias [Cout] (computes them if needed).
  const Tensor& folded_weight(const Conv2d& conv, const BatchNorm2d& bn);
  const Tensor& folded_bias(const Conv2d& conv, const BatchNorm2d& bn);
  // Inference-only mode (Module::prepare_inference, called by the owner's on_prepare_inference): folds and
  // packs now, then releases what the fold replaces: the conv's plain weight always (the folded copy or its
  // panels stand in for it) and the folded copy too once packed.
  void prepare_inference(Conv2d& conv, const BatchNorm2d& bn);
  void invalidate() {
    valid_ = false;
    packed_.invalidate();
  }
  bool valid() const { return valid_; }

  static bool can_fold(const Tensor& x, const Conv2d& conv, const BatchNorm2d& bn);

 private:
  void compute(const Conv2d& conv, const BatchNorm2d& bn);
  // The folded path shared by the three forwards: conv on the folded, packed weights, then the release.
  Tensor run_folded(const Tensor& x, const Conv2d& conv, const BatchNorm2d& bn, bool relu, const Tensor& identity);
  // Once the folded weights are packed for a GEMM-based kernel, the plain folded copy is dead weight (a
  // third copy of the model's weights beside the parameters and the panels): drop it.
  void release_if_packed() {
    if (packed_.holds_weights() && weight_.defined()) {
      weight_.release_storage();  // to the system, not into the activation cache
      weight_ = Tensor();
    }
  }
  Tensor weight_, bias_;
  PackedConvCache packed_;  // weight_ packed for the inference kernels
  bool valid_ = false;
};

}  // namespace omniloc
