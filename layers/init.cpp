#include "layers/init.h"

#include <cmath>
#include <stdexcept>

namespace omniloc::init {

namespace {
int64_t receptive_field(const Tensor& w) {
  int64_t r = 1;
  for (int64_t d = 2; d < w.dim(); ++d) r *= w.size(d);
  return r;
}
void need_contiguous(const Tensor& t, const char* what) {
  if (!t.defined() || !t.is_contiguous())
    throw std::invalid_argument(std::string(what) + ": needs a defined contiguous tensor");
}
}  // namespace

int64_t fan_in(const Tensor& w) {
  if (w.dim() < 2) throw std::invalid_argument("fan_in: tensor of shape " + shape_to_string(w.shape()));
  return w.size(1) * receptive_field(w);
}
int64_t fan_out(const Tensor& w) {
  if (w.dim() < 2) throw std::invalid_argument("fan_out: tensor of shape " + shape_to_string(w.shape()));
  return w.size(0) * receptive_field(w);
}

void normal_(Tensor& t, Rng& rng, float mean, float stddev) {
  need_contiguous(t, "init::normal_");
  float* p = t.data();
  const int64_t n = t.numel();  // hoisted: numel() walks the shape, once per element was 11 % of a start-up
  for (int64_t i = 0; i < n; ++i) p[i] = rng.normal(mean, stddev);
}

void uniform_(Tensor& t, Rng& rng, float low, float high) {
  need_contiguous(t, "init::uniform_");
  float* p = t.data();
  const int64_t n = t.numel();
  for (int64_t i = 0; i < n; ++i) p[i] = rng.uniform(low, high);
}

void constant_(Tensor& t, float value) {
  need_contiguous(t, "init::constant_");
  t.fill_(value);
}

void kaiming_normal_fan_out_(Tensor& w, Rng& rng) {
  normal_(w, rng, 0.0f, static_cast<float>(std::sqrt(2.0 / static_cast<double>(fan_out(w)))));
}

void torch_default_(Tensor& weight, Tensor* bias, Rng& rng) {
  const float bound = static_cast<float>(1.0 / std::sqrt(static_cast<double>(fan_in(weight))));
  uniform_(weight, rng, -bound, bound);
  if (bias && bias->defined()) uniform_(*bias, rng, -bound, bound);
}

void trunc_normal_(Tensor& t, Rng& rng, float stddev, float low, float high) {
  need_contiguous(t, "init::trunc_normal_");
  float* p = t.data();
  const int64_t n = t.numel();
  for (int64_t i = 0; i < n; ++i) {
    float v;
    do v = rng.normal(0.0f, stddev);
    while (v < low || v > high);
    p[i] = v;
  }
}

}  // namespace omniloc::init
