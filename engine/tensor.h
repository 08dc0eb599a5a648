// omniloc's one tensor type.
//
// A Tensor is a cheap handle (shared_ptr) to a TensorImpl: a float32 Storage aligned to 64 bytes, an element
// offset, a shape and strides in elements. Copying a Tensor copies the handle, never the data; clone() copies
// the data. Activations are NCHW, as PyTorch stores them (docs/layout.md says why).
//
//   Tensor x = Tensor::zeros({1, 3, 128, 512});
//   x.at({0, 2, 5, 7}) = 1.0f;
//   Tensor w = Tensor::randn({16, 3, 3, 3}, rng).set_requires_grad(true);
//   Tensor y = ops::conv2d(x, w, {}, {.stride_h = 2, .stride_w = 2, .pad_h = 1, .pad_w = 1});
//   ops::sum(y).backward();            // w.grad() now holds d sum(y) / d w
//
// Autograd state (requires_grad, grad) lives on the TensorImpl, so every handle to it sees the same gradient.
#pragma once

#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <memory>
#include <string>
#include <vector>

namespace omniloc {

using Shape = std::vector<int64_t>;

std::string shape_to_string(const Shape& shape);
int64_t shape_numel(const Shape& shape);
Shape contiguous_strides(const Shape& shape);

class Rng;

// A float32 buffer aligned to 64 bytes (one cache line, one AVX-512 vector). Freed buffers go back to a
// size-bucketed cache, so a warm inference loop allocates nothing from the system.
class Storage {
 public:
  explicit Storage(size_t numel);
  ~Storage();
  Storage(const Storage&) = delete;
  Storage& operator=(const Storage&) = delete;
  float* data() { return data_; }
  const float* data() const { return data_; }
  size_t numel() const { return numel_; }

 private:
  float* data_ = nullptr;
  size_t numel_ = 0;
  size_t capacity_ = 0;
};

// Drops every cached buffer (after a big model is freed, say).
void release_cached_storage();
// Bytes currently allocated for storages (live plus cached), and the peak since start or the last reset.
size_t storage_bytes_in_use();
size_t storage_bytes_peak();
void reset_storage_peak();

struct TensorImpl;

class Tensor {
 public:
  Tensor() = default;

  static Tensor empty(const Shape& shape);
  static Tensor zeros(const Shape& shape);
  static Tensor ones(const Shape& shape);
  static Tensor full(const Shape& shape, float value);
  static Tensor from_vector(const Shape& shape, const std::vector<float>& values);
  static Tensor randn(const Shape& shape, Rng& rng, float mean = 0.0f, float stddev = 1.0f);
  static Tensor uniform(const Shape& shape, Rng& rng, float low, float high);

  bool defined() const { return impl_ != nullptr; }
  const Shape& shape() const;
  const Shape& strides() const;
  int64_t dim() const;
  int64_t size(int64_t d) const;  // negative d counts from the end
  int64_t stride(int64_t d) const;
  int64_t numel() const;
  int64_t offset() const;
  bool is_contiguous() const;

  // Pointer to element 0 (storage + offset). Only meaningful as a flat array when is_contiguous().
  float* data();
  const float* data() const;
  const std::shared_ptr<Storage>& storage() const;

  float& at(std::initializer_list<int64_t> index);
  float at(std::initializer_list<int64_t> index) const;
  float item() const;  // the one element of a 1-element tensor
  std::vector<float> to_vector() const;  // in logical (row-major) order, whatever the strides

  Tensor clone() const;       // contiguous copy, no autograd history
  Tensor contiguous() const;  // *this if already contiguous, else a copy (recorded for autograd)
  Tensor detach() const;      // same storage, no autograd history, requires_grad false
  Tensor view(const Shape& shape) const;  // same storage, new shape; needs is_contiguous(); no autograd
  void copy_(const Tensor& src);  // element-wise copy into this tensor's storage (shapes must match)
  void fill_(float value);

  // Autograd.
  bool requires_grad() const;
  Tensor& set_requires_grad(bool on);
  Tensor grad() const;  // undefined until a backward pass reaches this tensor
  void set_grad(const Tensor& g);
  void zero_grad();     // drops the gradient
  void backward() const;  // this must hold one element; seeds d(this)/d(this) = 1

  TensorImpl* impl() const { return impl_.get(); }
  bool same_as(const Tensor& other) const { return impl_ == other.impl_; }

  // Builds a tensor over existing storage (views, arenas).
  static Tensor make(std::shared_ptr<Storage> storage, int64_t offset, Shape shape, Shape strides);

 private:
  std::shared_ptr<TensorImpl> impl_;
};

struct TensorImpl {
  std::shared_ptr<Storage> storage;
  int64_t offset = 0;
  Shape shape;
  Shape strides;
  bool requires_grad = false;
  Tensor grad;
};

// Throws std::invalid_argument with `what` and the two shapes unless a.shape() == b.shape().
void check_same_shape(const Tensor& a, const Tensor& b, const char* what);

}  // namespace omniloc
