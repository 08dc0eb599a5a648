// Element-wise add and mul with NumPy broadcasting, scale, and the full reductions sum and mean.
//
// Broadcasting: shapes are aligned at the right and size-1 dimensions stretch. Three forward paths:
//   same shape                           -> kernels::add_same_shape / mul_same_shape
//   one operand is a "channel block"     -> kernels::channel_affine (bias [C] on [N, C], SE gate [N,C,1,1] on
//     (its non-1 dims are one run of       [N,C,H,W], ConvNeXt layer scale [C,1,1] on [N,C,H,W]): the other
//     the other's dims)                    operand is read as [outer, channels, inner]
//   anything else                        -> an odometer over the output with per-operand broadcast strides.
// Backward: each operand's gradient is the output gradient (times the other operand, for mul) summed over the
// dimensions that operand was broadcast along (reduce_to_shape).
#include <algorithm>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/autograd.h"
#include "engine/kernels/pointwise.h"
#include "engine/ops.h"
#include "engine/threading.h"

namespace omniloc::ops {

namespace {

Shape broadcast_shapes(const Shape& a, const Shape& b, const char* op) {
  const size_t rank = std::max(a.size(), b.size());
  Shape out(rank);
  for (size_t i = 0; i < rank; ++i) {
    const int64_t da = i < rank - a.size() ? 1 : a[i - (rank - a.size())];
    const int64_t db = i < rank - b.size() ? 1 : b[i - (rank - b.size())];
    if (da != db && da != 1 && db != 1)
      throw std::invalid_argument(std::string(op) + ": shapes " + shape_to_string(a) + " and " + shape_to_string(b) +
                                  " cannot be broadcast (dimension " + std::to_string(i) + ")");
    out[i] = da == 1 ? db : da;
  }
  return out;
}

// `small` left-padded with 1s to `rank` dimensions.
Shape pad_left(const Shape& small, size_t rank) {
  Shape p(rank - small.size(), 1);
  p.insert(p.end(), small.begin(), small.end());
  return p;
}

// If `small` (broadcast to `big`, which is the output shape) has its non-1 dimensions in one contiguous run
// [first, last) equal to big's, returns big viewed as [outer, channels, inner] around that run.
std::optional<kernels::ChannelAffineShape> channel_block(const Shape& big, const Shape& small_in) {
  if (small_in.size() > big.size()) return std::nullopt;
  const Shape small = pad_left(small_in, big.size());
  int64_t first = -1, last = -1;
  for (size_t i = 0; i < big.size(); ++i) {
    if (small[i] == 1) continue;
    if (small[i] != big[i]) return std::nullopt;
    if (first < 0) first = static_cast<int64_t>(i);
    else if (last != static_cast<int64_t>(i)) return std::nullopt;  // a gap of 1s inside the run
    last = static_cast<int64_t>(i) + 1;
  }
  kernels::ChannelAffineShape s;
  if (first < 0) first = last = static_cast<int64_t>(big.size());  // a broadcast scalar
  for (int64_t i = 0; i < first; ++i) s.outer *= big[i];
  for (int64_t i = first; i < last; ++i) s.channels *= big[i];
  for (size_t i = static_cast<size_t>(last); i < big.size(); ++i) s.inner *= big[i];
  return s;
}

// Strides of `t` (contiguous) as seen from the output shape: 0 along broadcast dimensions.
Shape broadcast_strides(const Shape& t_shape, const Shape& out) {
  const Shape padded = pad_left(t_shape, out.size());
  const Shape st = contiguous_strides(padded);
  Shape s(out.size());
  for (size_t i = 0; i < out.size(); ++i) s[i] = padded[i] == 1 ? 0 : st[i];
  return s;
}

template <class F>
void broadcast_general(const Tensor& a, const Tensor& b, const Shape& out, float* py, F f) {
  const Shape sa = broadcast_strides(a.shape(), out), sb = broadcast_strides(b.shape(), out);
  const float* pa = a.data();
  const float* pb = b.data();
  const int64_t n = shape_numel(out);
  Shape idx(out.size(), 0);  // inline: no heap allocation
  int64_t oa = 0, ob = 0;
  for (int64_t i = 0; i < n; ++i) {
    py[i] = f(pa[oa], pb[ob]);
    for (size_t d = out.size(); d-- > 0;) {
      if (++idx[d] < out[d]) {
        oa += sa[d];
        ob += sb[d];
        break;
      }
      oa -= sa[d] * (out[d] - 1);
      ob -= sb[d] * (out[d] - 1);
      idx[d] = 0;
    }
  }
}

enum class Binary { Add, Mul };

// The forward of a op b with broadcasting, on contiguous operands.
// Into y, of the broadcast shape `out`: the forward's own arithmetic, so a recompute gives its bits.
void binary_forward_into(Binary op, const Tensor& a, const Tensor& b, const Shape& out, float* y) {
  if (a.shape() == b.shape()) {
    if (op == Binary::Add) kernels::add_same_shape(a.data(), b.data(), y, shape_numel(out));
    else kernels::mul_same_shape(a.data(), b.data(), y, shape_numel(out));
    return;
  }
  // Both + and * are commutative in IEEE arithmetic, so the channel operand may be either side.
  for (int side = 0; side < 2; ++side) {
    const Tensor& big = side == 0 ? a : b;
    const Tensor& small = side == 0 ? b : a;
    if (big.shape() != out) continue;
    if (auto s = channel_block(out, small.shape())) {
      if (op == Binary::Add) kernels::channel_affine(*s, big.data(), nullptr, small.data(), y);
      else kernels::channel_affine(*s, big.data(), small.data(), nullptr, y);
      return;
    }
  }
  if (op == Binary::Add) broadcast_general(a, b, out, y, [](float u, float v) { return u + v; });
  else broadcast_general(a, b, out, y, [](float u, float v) { return u * v; });
}

Tensor binary_forward(Binary op, const Tensor& a, const Tensor& b) {
  Tensor y = Tensor::empty(broadcast_shapes(a.shape(), b.shape(), op == Binary::Add ? "add" : "mul"));
  binary_forward_into(op, a, b, y.shape(), y.data());
  return y;
}

// Sums g (of the broadcast output shape) down to `shape`, in double, in a fixed order.
Tensor reduce_to_shape(const Tensor& g, const Shape& shape) {
  if (g.shape() == shape) return g;
  Tensor out = Tensor::empty(shape);
  std::vector<double> acc(static_cast<size_t>(out.numel()), 0.0);
  if (auto s = channel_block(g.shape(), shape)) {
    const float* pg = g.data();
    const int64_t C = s->channels, inner = s->inner;
#pragma omp parallel for schedule(static) num_threads(num_threads()) if (g.numel() > (1 << 16))
    for (int64_t c = 0; c < C; ++c) {
      double total = 0.0;
      for (int64_t o = 0; o < s->outer; ++o) {
        const float* row = pg + (o * C + c) * inner;
        for (int64_t i = 0; i < inner; ++i) total += row[i];
      }
      acc[static_cast<size_t>(c)] = total;
    }
  } else {
    const Shape& gs = g.shape();
    const Shape st = broadcast_strides(shape, gs);
    const float* pg = g.data();
    std::vector<int64_t> idx(gs.size(), 0);
    int64_t off = 0;
    for (int64_t i = 0, n = g.numel(); i < n; ++i) {
      acc[static_cast<size_t>(off)] += pg[i];
      for (size_t d = gs.size(); d-- > 0;) {
        if (++idx[d] < gs[d]) {
          off += st[d];
          break;
        }
        off -= st[d] * (gs[d] - 1);
        idx[d] = 0;
      }
    }
  }
  float* po = out.data();
  for (size_t i = 0; i < acc.size(); ++i) po[i] = static_cast<float>(acc[i]);
  return out;
}

}  // namespace

// ---- add: y = a + b;  ga = reduce(gy), gb = reduce(gy) ---------------------------------------------------

Tensor add(const Tensor& a_in, const Tensor& b_in) {
  const Tensor a = a_in.contiguous(), b = b_in.contiguous();
  Tensor y = binary_forward(Binary::Add, a, b);
  if (any_requires_grad({&a, &b})) {
    // Only the operands' gradient slots: add's backward reads no values.
    const GradTarget ta(a), tb(b);
    record_op("add", y, [ta, tb](const Tensor& grad_output) {
      const Tensor gy = grad_output.contiguous();
      // Both operands' gradients are gy itself, one buffer (see accumulate_grad_passed_on): no copy of it.
      if (ta.requires_grad()) accumulate_grad_passed_on(ta, reduce_to_shape(gy, ta.shape()));
      if (tb.requires_grad()) accumulate_grad_passed_on(tb, reduce_to_shape(gy, tb.shape()));
    });
    // The sum again from its operands (kept or recomputable): a residual block's output need not be kept.
    const SavedTensor sa(a), sb(b);
    register_recompute(y, sa.depth() + sb.depth() + 1, [sa, sb, shape = y.shape()](float* out) {
      binary_forward_into(Binary::Add, sa.values(), sb.values(), shape, out);
    });
  }
  return y;
}

// ---- mul: y = a * b;  ga = reduce(gy * b), gb = reduce(gy * a) -------------------------------------------

Tensor mul(const Tensor& a_in, const Tensor& b_in) {
  const Tensor a = a_in.contiguous(), b = b_in.contiguous();
  Tensor y = binary_forward(Binary::Mul, a, b);
  if (any_requires_grad({&a, &b})) {
    // Each operand's values only if the other one's gradient needs them.
    const GradTarget ta(a), tb(b);
    const SavedTensor a_values = tb.requires_grad() ? SavedTensor(a) : SavedTensor();
    const SavedTensor b_values = ta.requires_grad() ? SavedTensor(b) : SavedTensor();
    record_op("mul", y, [ta, tb, a_values, b_values](const Tensor& grad_output) {
      const Tensor gy = grad_output.contiguous();
      if (ta.requires_grad())
        accumulate_grad(ta, reduce_to_shape(binary_forward(Binary::Mul, gy, b_values.values()), ta.shape()));
      if (tb.requires_grad())
        accumulate_grad(tb, reduce_to_shape(binary_forward(Binary::Mul, gy, a_values.values()), tb.shape()));
    });
    // When the backward keeps both operands (the SE gate times a recomputable activation), y is recomputable.
    if (a_values.defined() && b_values.defined())
      register_recompute(y, a_values.depth() + b_values.depth() + 1,
                         [a_values, b_values, shape = y.shape()](float* out) {
                           binary_forward_into(Binary::Mul, a_values.values(), b_values.values(), shape, out);
                         });
  }
  return y;
}

// ---- scale: y = x * factor;  gx = gy * factor -------------------------------------------------------------

Tensor scale(const Tensor& x_in, float factor) {
  const Tensor x = x_in.contiguous();
  Tensor y = Tensor::empty(x.shape());
  const kernels::ChannelAffineShape flat{1, 1, x.numel(), false};
  kernels::channel_affine(flat, x.data(), &factor, nullptr, y.data());
  if (any_requires_grad({&x})) {
    record_op("scale", y, [tx = GradTarget(x), factor](const Tensor& grad_output) {
      const Tensor gy = grad_output.contiguous();
      Tensor gx = Tensor::empty(tx.shape());
      const kernels::ChannelAffineShape s{1, 1, tx.numel(), false};
      kernels::channel_affine(s, gy.data(), &factor, nullptr, gx.data());
      accumulate_grad_owned(tx, std::move(gx));
    });
  }
  return y;
}

// ---- sum and mean over every element: y = sum x (or / n);  gx = gy (or gy / n) everywhere ----------------

namespace {

// Deterministic whatever the thread count: fixed-size blocks summed in double, then the blocks in order.
double sum_all(const float* p, int64_t n) {
  constexpr int64_t kBlock = 1 << 14;
  const int64_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<double> partial(static_cast<size_t>(blocks), 0.0);
#pragma omp parallel for schedule(static) num_threads(num_threads()) if (blocks > 4)
  for (int64_t k = 0; k < blocks; ++k) {
    double s = 0.0;
    for (int64_t i = k * kBlock; i < std::min(n, (k + 1) * kBlock); ++i) s += p[i];
    partial[static_cast<size_t>(k)] = s;
  }
  double total = 0.0;
  for (double s : partial) total += s;
  return total;
}

Tensor reduce_all(const Tensor& x_in, bool average) {
  const Tensor x = x_in.contiguous();
  const int64_t n = x.numel();
  const double total = sum_all(x.data(), n);
  Tensor y = Tensor::full({}, static_cast<float>(average ? total / static_cast<double>(n) : total));
  if (any_requires_grad({&x})) {
    record_op(average ? "mean" : "sum", y, [tx = GradTarget(x), n, average](const Tensor& grad_output) {
      const double g = grad_output.item();
      accumulate_grad_owned(tx,
                            Tensor::full(tx.shape(), static_cast<float>(average ? g / static_cast<double>(n) : g)));
    });
  }
  return y;
}

}  // namespace

Tensor sum(const Tensor& x) { return reduce_all(x, false); }
Tensor mean(const Tensor& x) { return reduce_all(x, true); }

}  // namespace omniloc::ops
