// The differentiable operations, each with forward and backward (engine/ops/<family>.cpp, side by side).
//
// Layout: activations are NCHW float32 (docs/layout.md). Every op accepts non-contiguous inputs (it makes them
// contiguous first) and returns a fresh contiguous tensor. When grad mode is on and an input requires grad,
// the op records its backward on the tape (engine/autograd.h).
//
// Shape legend used in the comments: N batch, C channels, H x W spatial, K kernel, G groups.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/tensor.h"

namespace omniloc {
class Rng;
}
namespace omniloc::kernels {
struct PackedConvWeights;
enum class ConvActivation : int;
}

namespace omniloc::ops {

// ---- convolution and linear (engine/ops/conv2d.cpp, engine/ops/linear.cpp) ------------------------------

struct Conv2dOptions {
  int stride_h = 1, stride_w = 1;
  int pad_h = 0, pad_w = 0;
  int dilation_h = 1, dilation_w = 1;
  int groups = 1;
};

// x [N, Cin, H, W], weight [Cout, Cin/G, Kh, Kw], bias [Cout] or undefined -> [N, Cout, Ho, Wo].
Tensor conv2d(const Tensor& x, const Tensor& weight, const Tensor& bias, const Conv2dOptions& options);

// Inference only (no tape: throws std::logic_error if grad mode is on and an input requires grad): the same
// convolution with the weights packed once (pack_conv2d_weight, kept by the layer), and max(0, .) fused in
// when `relu`.
kernels::PackedConvWeights pack_conv2d_weight(const Tensor& weight, const Conv2dOptions& options);
// With `residual` (defined, the output's shape), y = act(conv(x) + bias + residual): a ResNet block's sum.
// `weight` may be undefined when packed.holds_weights() (the layer released its plain copy).
Tensor conv2d_inference(const Tensor& x, const Tensor& weight, const kernels::PackedConvWeights& packed,
                        const Tensor& bias, const Conv2dOptions& options, bool relu = false,
                        const Tensor& residual = Tensor());
// The same with any of the kernels' fused activations (kernels::ConvActivation: none, relu, hardswish).
Tensor conv2d_inference(const Tensor& x, const Tensor& weight, const kernels::PackedConvWeights& packed,
                        const Tensor& bias, const Conv2dOptions& options, kernels::ConvActivation activation,
                        const Tensor& residual);

// x [..., in], weight [out, in], bias [out] or undefined -> [..., out]   (y = x W^T + b, as nn.Linear)
Tensor linear(const Tensor& x, const Tensor& weight, const Tensor& bias);

// a [M, K] x b [K, N] -> [M, N]
Tensor matmul(const Tensor& a, const Tensor& b);

// ---- normalisation (engine/ops/batch_norm.cpp, engine/ops/layer_norm.cpp) -------------------------------

struct BatchNormOptions {
  bool training = false;
  float momentum = 0.1f;  // PyTorch's convention: running = (1 - momentum) * running + momentum * batch
  float eps = 1e-5f;
  // relu(batch_norm(x)) as one op (a conv-BN-ReLU in training): one pass for the affine map and the ReLU, and a
  // backward that masks the gradient row by row instead of a ReLU backward reading and writing it whole. The
  // same output and gradients as ops::relu of the plain op, bit for bit (up to the sign of zeros; tests/engine).
  bool relu = false;
};

// x [N, C, H, W] (or [N, C]); weight, bias, running_mean, running_var [C].
// Training: normalises with the batch statistics (biased variance) and updates the running statistics in
// place (unbiased variance), as torch.nn.BatchNorm2d does. Eval: uses the running statistics.
Tensor batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, Tensor& running_mean,
                  Tensor& running_var, const BatchNormOptions& options);

// relu(batch_norm(x) + residual) as one op (a ResNet block's end in training): residual has x's shape; one pass
// forward (affine, sum and ReLU), and a backward that masks the gradient row by row and hands the masked gradient
// to the residual, instead of a ReLU backward and an add. options.relu is implied. The same values as
// ops::relu(ops::add(batch_norm(x), residual)) bit for bit forward; the same gradients (tests/engine).
Tensor batch_norm_add_relu(const Tensor& x, const Tensor& weight, const Tensor& bias, Tensor& running_mean,
                           Tensor& running_var, const Tensor& residual, const BatchNormOptions& options);

// ConvNeXt's LayerNorm2d: x [N, C, H, W] normalised over C at every pixel; weight, bias [C].
Tensor layer_norm_channels(const Tensor& x, const Tensor& weight, const Tensor& bias, float eps);

// nn.LayerNorm(last dim): x [..., C]; weight, bias [C].
Tensor layer_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, float eps);

// ---- activations (engine/ops/activations.cpp) -----------------------------------------------------------

Tensor relu(const Tensor& x);
Tensor hardswish(const Tensor& x);    // x * relu6(x + 3) / 6
Tensor hardsigmoid(const Tensor& x);  // relu6(x + 3) / 6
Tensor silu(const Tensor& x);         // x * sigmoid(x)
Tensor sigmoid(const Tensor& x);
Tensor gelu(const Tensor& x);         // exact: x * 0.5 * (1 + erf(x / sqrt 2))
Tensor relu6(const Tensor& x);        // min(max(x, 0), 6)
// In-place inference variants (no autograd: they throw if grad mode is on and x requires grad).
Tensor& relu_(Tensor& x);
Tensor& relu6_(Tensor& x);
Tensor& hardswish_(Tensor& x);
Tensor& hardsigmoid_(Tensor& x);
Tensor& silu_(Tensor& x);
Tensor& sigmoid_(Tensor& x);
Tensor& gelu_(Tensor& x);

// ---- element-wise with broadcasting (engine/ops/elementwise.cpp) ----------------------------------------

// NumPy broadcasting: shapes are aligned at the right, size-1 dimensions stretch.
// The cases the backbones need ([N,C,H,W] * [N,C,1,1] for SE, [N,C,H,W] * [C,1,1] for layer scale) are fast.
Tensor add(const Tensor& a, const Tensor& b);
Tensor mul(const Tensor& a, const Tensor& b);
Tensor scale(const Tensor& x, float factor);
Tensor sum(const Tensor& x);   // all elements -> shape [] (one element)
Tensor mean(const Tensor& x);  // all elements -> shape []

// ---- pooling (engine/ops/pooling.cpp) -------------------------------------------------------------------

struct MaxPool2dOptions {
  int kernel_h = 1, kernel_w = 1;
  int stride_h = 1, stride_w = 1;
  int pad_h = 0, pad_w = 0;
  bool ceil_mode = false;
};
Tensor max_pool2d(const Tensor& x, const MaxPool2dOptions& options);

// PyTorch's bins: start = floor(i * In / Out), end = ceil((i + 1) * In / Out); any In and Out >= 1.
Tensor adaptive_avg_pool2d(const Tensor& x, int64_t out_h, int64_t out_w);

// ---- regularisation (engine/ops/dropout.cpp) ------------------------------------------------------------

// Identity unless training; then zeroes with probability p and scales survivors by 1 / (1 - p).
Tensor dropout(const Tensor& x, float p, bool training, Rng& rng);
// torchvision.ops.stochastic_depth, mode "row": one Bernoulli(1 - p) per sample, survivors scaled by 1/(1-p).
Tensor stochastic_depth(const Tensor& x, float p, bool training, Rng& rng);

// ---- shape (engine/ops/shape.cpp) -----------------------------------------------------------------------

Tensor reshape(const Tensor& x, const Shape& shape);  // one dimension may be -1
Tensor flatten(const Tensor& x, int64_t start_dim = 1);
Tensor permute(const Tensor& x, const std::vector<int64_t>& dims);  // contiguous result

// ---- classification (engine/ops/softmax.cpp) ------------------------------------------------------------

Tensor softmax(const Tensor& x);      // over the last dimension
Tensor log_softmax(const Tensor& x);  // over the last dimension
// logits [N, C], targets N class indices in [0, C) -> mean cross-entropy, shape [].
Tensor cross_entropy(const Tensor& logits, const std::vector<int64_t>& targets);

}  // namespace omniloc::ops
