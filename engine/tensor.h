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
#include <type_traits>
#include <vector>

namespace omniloc {

// A tensor's dimensions (or strides): a vector of int64_t with room for 8 inline, so making a shape, copying
// one and building a tensor allocate nothing from the heap (the inference path builds hundreds per image).
// More than 8 dimensions spill to the heap. It converts to and from std::vector<int64_t> and reads like one.
class Shape {
 public:
  using value_type = int64_t;
  using size_type = size_t;
  using difference_type = std::ptrdiff_t;
  using reference = int64_t&;
  using const_reference = const int64_t&;
  using pointer = int64_t*;
  using const_pointer = const int64_t*;
  using iterator = int64_t*;
  using const_iterator = const int64_t*;
  static constexpr size_t kInline = 8;

  Shape() = default;
  explicit Shape(size_t n, int64_t value = 0) { assign(n, value); }
  Shape(std::initializer_list<int64_t> values) { assign(values.begin(), values.end()); }
  template <class It, class = std::enable_if_t<!std::is_integral_v<It>>>
  Shape(It first, It last) {
    assign(first, last);
  }
  Shape(const std::vector<int64_t>& values) { assign(values.begin(), values.end()); }  // NOLINT: implicit
  Shape(const Shape& other) { assign(other.begin(), other.end()); }
  Shape(Shape&& other) noexcept { take(other); }
  Shape& operator=(const Shape& other) {
    if (this != &other) assign(other.begin(), other.end());
    return *this;
  }
  Shape& operator=(Shape&& other) noexcept {
    if (this != &other) {
      release();
      take(other);
    }
    return *this;
  }
  Shape& operator=(std::initializer_list<int64_t> values) {
    assign(values.begin(), values.end());
    return *this;
  }
  ~Shape() { release(); }
  operator std::vector<int64_t>() const { return std::vector<int64_t>(begin(), end()); }  // NOLINT: implicit

  size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  size_t capacity() const { return capacity_; }
  int64_t* data() { return data_; }
  const int64_t* data() const { return data_; }
  iterator begin() { return data_; }
  iterator end() { return data_ + size_; }
  const_iterator begin() const { return data_; }
  const_iterator end() const { return data_ + size_; }
  const_iterator cbegin() const { return data_; }
  const_iterator cend() const { return data_ + size_; }
  int64_t& operator[](size_t i) { return data_[i]; }
  int64_t operator[](size_t i) const { return data_[i]; }
  int64_t& at(size_t i);
  int64_t at(size_t i) const;
  int64_t& front() { return data_[0]; }
  int64_t front() const { return data_[0]; }
  int64_t& back() { return data_[size_ - 1]; }
  int64_t back() const { return data_[size_ - 1]; }

  void reserve(size_t n);
  void clear() { size_ = 0; }
  void resize(size_t n, int64_t value = 0);
  void push_back(int64_t v) {
    if (size_ == capacity_) reserve(capacity_ * 2);
    data_[size_++] = v;
  }
  void emplace_back(int64_t v) { push_back(v); }
  void pop_back() { --size_; }
  void assign(size_t n, int64_t value);
  template <class It>
  void assign(It first, It last) {
    clear();
    for (; first != last; ++first) push_back(static_cast<int64_t>(*first));
  }
  iterator insert(const_iterator pos, int64_t value) { return insert(pos, &value, &value + 1); }
  iterator insert(const_iterator pos, size_t n, int64_t value);
  template <class It, class = std::enable_if_t<!std::is_integral_v<It>>>
  iterator insert(const_iterator pos, It first, It last) {
    // Copy first: the range may live in this very shape.
    const Shape values(first, last);
    return insert_values(pos, values.data(), values.size());
  }
  iterator erase(const_iterator pos) { return erase(pos, pos + 1); }
  iterator erase(const_iterator first, const_iterator last);

  friend bool operator==(const Shape& a, const Shape& b);
  friend bool operator!=(const Shape& a, const Shape& b) { return !(a == b); }
  friend bool operator<(const Shape& a, const Shape& b);

 private:
  iterator insert_values(const_iterator pos, const int64_t* values, size_t n);
  void release();
  void take(Shape& other) noexcept;

  int64_t* data_ = inline_;
  uint32_t size_ = 0, capacity_ = kInline;
  int64_t inline_[kInline];
};

std::string shape_to_string(const Shape& shape);
int64_t shape_numel(const Shape& shape);
Shape contiguous_strides(const Shape& shape);

class Rng;

// A float32 buffer aligned to 64 bytes (one cache line, one AVX-512 vector). Buffers from 64 KiB up come from
// a best-fit arena whose freed ranges serve any later size (engine/storage_arena.h); smaller freed buffers go
// back to a size-bucketed cache. Either way a warm inference loop or training step allocates nothing from the
// system.
class Storage {
 public:
  explicit Storage(size_t numel);
  ~Storage();
  Storage(const Storage&) = delete;
  Storage& operator=(const Storage&) = delete;
  float* data() { return data_; }
  const float* data() const { return data_; }
  size_t numel() const { return numel_; }
  // When this storage dies, its buffer goes back to the system instead of the cache (weights released for
  // inference: nothing will reuse a buffer of their size, and keeping it would keep the memory).
  void free_to_system_when_done() { uncached_ = true; }

 private:
  float* data_ = nullptr;
  size_t numel_ = 0;
  size_t capacity_ = 0;
  bool uncached_ = false;
};

// Drops every cached buffer (after a big model is freed, say).
void release_cached_storage();
// Bytes currently allocated for storages (live plus cached), and the peak since start or the last reset.
size_t storage_bytes_in_use();
// The part of storage_bytes_in_use() that is freed buffers the cache keeps for reuse (not live tensors).
size_t storage_bytes_cached();
size_t storage_bytes_peak();
// Bytes of live storages only (what tensors hold, not what the allocator keeps), and their peak since start or
// the last reset_storage_peak(): the floor any allocator could reach.
size_t storage_bytes_live();
size_t storage_bytes_live_peak();
void reset_storage_peak();

struct TensorImpl;
struct AutogradSlot;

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

  // Inference-only models (Module::prepare_inference) drop the plain copy of weights that packed panels
  // replace: the tensor keeps its shape but no data; data() then throws std::logic_error saying so.
  // The buffer is freed to the system once no view shares it.
  void release_storage();
  bool has_storage() const;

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

// Where a tensor's gradient lives, apart from its data: the tape and the ops' backward closures hold this slot
// (engine/autograd.h GradTarget) for a tensor whose values they do not read, so holding the route for its
// gradient does not keep its buffer alive. Created when the tensor first requires grad or gets a gradient.
struct AutogradSlot {
  Tensor grad;
};

struct TensorImpl {
  std::shared_ptr<Storage> storage;
  int64_t offset = 0;
  Shape shape;
  Shape strides;
  bool requires_grad = false;
  // The gradient (Tensor::grad() reads autograd->grad); null until needed. Was a `Tensor grad` member:
  // nothing outside engine/tensor.cpp and engine/autograd.cpp read that.
  std::shared_ptr<AutogradSlot> autograd;
  // Ensures `autograd` exists and returns it.
  const std::shared_ptr<AutogradSlot>& autograd_slot();
};

// Throws std::invalid_argument with `what` and the two shapes unless a.shape() == b.shape().
void check_same_shape(const Tensor& a, const Tensor& b, const char* what);

}  // namespace omniloc
