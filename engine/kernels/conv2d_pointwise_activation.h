// The inference activations of the direct convolution kernels (pointwise, conv2d_pointwise_impl.h, and
// depthwise, conv2d_depthwise_impl.h), applied to a vector of outputs while it is still in a register.
// Written against the kernels' thin vector type V (add, mul, div, max, min, zero, set1) and in the same
// operation order as the element-wise ops' reference (kernels::unary_reference in pointwise.h):
//   relu(v)      = max(v, 0)
//   hardswish(v) = v * min(max(v + 3, 0), 6) / 6
// so the fused result equals conv-then-op bit for bit (IEEE add, mul, div and the comparisons are exact
// operations; max(NaN, 0) is 0 in both, as the reference's "x > 0 ? x : 0").
//   silu(v)      = v / (1 + exp(-v))  (silu_simd.h: the element-wise ops' vector SiLU on a register, the
//                                      reference's std::exp on one float; they differ by the polynomial exp)
#pragma once

#include <type_traits>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/silu_simd.h"

namespace omniloc::kernels::conv_activation_detail {
namespace {

// An activation on one register, known at compile time, and with_activation(act, body), which calls
// body(std::integral_constant<ConvActivation, A>{}) for the run-time act: a register tile's store loop then
// unrolls with no switch per vector, so its accumulators stay in registers (with apply()'s switch inside the
// loop GCC kept the 6 x 4 tiles of the direct 1x1 and expansion kernels on the stack: 24 stores and 24 loads
// before the K loop and again after it, ~30 % of a K = 16 tile).
template <class V, ConvActivation A>
inline typename V::reg apply_static(typename V::reg v) {
  if constexpr (A == ConvActivation::None) {
    return v;
  } else if constexpr (A == ConvActivation::Relu) {
    return V::max(v, V::zero());
  } else if constexpr (A == ConvActivation::Hardswish) {
    const typename V::reg r = V::min(V::max(V::add(v, V::set1(3.0f)), V::zero()), V::set1(6.0f));
    return V::div(V::mul(v, r), V::set1(6.0f));
  } else {
    return silu_detail::silu(v);
  }
}

template <class Body>
inline void with_activation(ConvActivation act, Body&& body) {
  switch (act) {
    case ConvActivation::None: body(std::integral_constant<ConvActivation, ConvActivation::None>{}); return;
    case ConvActivation::Relu: body(std::integral_constant<ConvActivation, ConvActivation::Relu>{}); return;
    case ConvActivation::Hardswish:
      body(std::integral_constant<ConvActivation, ConvActivation::Hardswish>{});
      return;
    case ConvActivation::Silu: body(std::integral_constant<ConvActivation, ConvActivation::Silu>{}); return;
  }
}

// The run-time form, for the stores that apply it to a vector or two (the same operations: one definition).
template <class V>
inline typename V::reg apply(ConvActivation act, typename V::reg v) {
  typename V::reg out = v;
  with_activation(act, [&](auto a) { out = apply_static<V, decltype(a)::value>(v); });
  return out;
}

// The same on one float (the kernels' partial last vector, and the plain post-pass of the other algorithms).
inline float apply_one(ConvActivation act, float v) {
  switch (act) {
    case ConvActivation::None: return v;
    case ConvActivation::Relu: return v > 0.0f ? v : 0.0f;
    case ConvActivation::Hardswish: {
      const float x3 = v + 3.0f;
      const float r = x3 > 0.0f ? (x3 < 6.0f ? x3 : 6.0f) : 0.0f;
      return v * r / 6.0f;
    }
    case ConvActivation::Silu: return silu_detail::silu(v);
  }
  return v;
}

}  // namespace
}  // namespace omniloc::kernels::conv_activation_detail
