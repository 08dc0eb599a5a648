#include "engine/tensor.h"

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <map>
#include <iterator>
#include <mutex>
#include <new>
#include <sstream>
#include <stdexcept>

#include "engine/autograd.h"
#include "engine/random.h"

namespace omniloc {

// ---- shapes ----------------------------------------------------------------------------------------------

std::string shape_to_string(const Shape& shape) {
  std::ostringstream os;
  os << '[';
  for (size_t i = 0; i < shape.size(); ++i) os << (i ? ", " : "") << shape[i];
  os << ']';
  return os.str();
}

int64_t shape_numel(const Shape& shape) {
  int64_t n = 1;
  for (int64_t d : shape) {
    if (d < 0) throw std::invalid_argument("negative dimension in shape " + shape_to_string(shape));
    if (d != 0 && n > INT64_MAX / d) throw std::overflow_error("shape too large: " + shape_to_string(shape));
    n *= d;
  }
  return n;
}

Shape contiguous_strides(const Shape& shape) {
  Shape strides(shape.size());
  int64_t s = 1;
  for (size_t i = shape.size(); i-- > 0;) {
    strides[i] = s;
    s *= std::max<int64_t>(shape[i], 1);
  }
  return strides;
}

void check_same_shape(const Tensor& a, const Tensor& b, const char* what) {
  if (a.shape() != b.shape())
    throw std::invalid_argument(std::string(what) + ": shape mismatch " + shape_to_string(a.shape()) + " vs " +
                                shape_to_string(b.shape()));
}

// ---- storage: 64-byte aligned, with a size-bucketed cache ------------------------------------------------

namespace {

constexpr size_t kAlignment = 64;

struct StorageCache {
  std::mutex mutex;
  std::multimap<size_t, float*> free_blocks;  // capacity (floats) -> block
  size_t cached_bytes = 0;
  std::atomic<size_t> bytes_in_use{0};
  std::atomic<size_t> bytes_peak{0};
  // Caching every size would pin memory forever after a big model; cap what we keep.
  static constexpr size_t kMaxCachedBytes = size_t(2) << 30;

  ~StorageCache() {
    for (auto& [cap, p] : free_blocks) std::free(p);
  }
};

StorageCache& cache() {
  static StorageCache* c = new StorageCache();  // leaked on purpose: storages may die during static teardown
  return *c;
}

// Round up so that near-equal sizes share blocks: 1/8 granularity within each power of two.
size_t bucket_capacity(size_t numel) {
  if (numel <= 16) return 16;
  size_t p = 1;
  while (p < numel) p <<= 1;
  const size_t step = std::max<size_t>(p / 16, 16);
  return (numel + step - 1) / step * step;
}

void note_allocated(size_t bytes) {
  auto& c = cache();
  const size_t now = c.bytes_in_use.fetch_add(bytes) + bytes;
  size_t peak = c.bytes_peak.load();
  while (now > peak && !c.bytes_peak.compare_exchange_weak(peak, now)) {
  }
}

}  // namespace

Storage::Storage(size_t numel) : numel_(numel) {
  capacity_ = bucket_capacity(numel);
  auto& c = cache();
  {
    std::lock_guard<std::mutex> lock(c.mutex);
    // The most recently freed block of this size (multimap keeps equal keys in insertion order): it is the
    // likeliest to be still in cache, so a layer writes its output into lines the last layers just used.
    const auto range = c.free_blocks.equal_range(capacity_);
    if (range.first != range.second) {
      const auto it = std::prev(range.second);
      data_ = it->second;
      c.free_blocks.erase(it);
      c.cached_bytes -= capacity_ * sizeof(float);
      return;
    }
  }
  const size_t bytes = capacity_ * sizeof(float);
  data_ = static_cast<float*>(std::aligned_alloc(kAlignment, (bytes + kAlignment - 1) / kAlignment * kAlignment));
  if (!data_) throw std::bad_alloc();
  note_allocated(bytes);
}

Storage::~Storage() {
  auto& c = cache();
  const size_t bytes = capacity_ * sizeof(float);
  std::lock_guard<std::mutex> lock(c.mutex);
  if (c.cached_bytes + bytes <= StorageCache::kMaxCachedBytes) {
    c.free_blocks.emplace(capacity_, data_);
    c.cached_bytes += bytes;
  } else {
    std::free(data_);
    c.bytes_in_use -= bytes;
  }
}

void release_cached_storage() {
  auto& c = cache();
  std::lock_guard<std::mutex> lock(c.mutex);
  for (auto& [cap, p] : c.free_blocks) {
    std::free(p);
    c.bytes_in_use -= cap * sizeof(float);
  }
  c.free_blocks.clear();
  c.cached_bytes = 0;
}

size_t storage_bytes_in_use() { return cache().bytes_in_use.load(); }
size_t storage_bytes_peak() { return cache().bytes_peak.load(); }
void reset_storage_peak() { cache().bytes_peak.store(cache().bytes_in_use.load()); }

// ---- tensor ----------------------------------------------------------------------------------------------

Tensor Tensor::make(std::shared_ptr<Storage> storage, int64_t offset, Shape shape, Shape strides) {
  if (strides.size() != shape.size()) throw std::invalid_argument("Tensor::make: strides rank != shape rank");
  Tensor t;
  t.impl_ = std::make_shared<TensorImpl>();
  t.impl_->storage = std::move(storage);
  t.impl_->offset = offset;
  t.impl_->shape = std::move(shape);
  t.impl_->strides = std::move(strides);
  return t;
}

Tensor Tensor::empty(const Shape& shape) {
  const int64_t n = shape_numel(shape);
  return make(std::make_shared<Storage>(static_cast<size_t>(n)), 0, shape, contiguous_strides(shape));
}

Tensor Tensor::zeros(const Shape& shape) { return full(shape, 0.0f); }
Tensor Tensor::ones(const Shape& shape) { return full(shape, 1.0f); }

Tensor Tensor::full(const Shape& shape, float value) {
  Tensor t = empty(shape);
  std::fill_n(t.data(), t.numel(), value);
  return t;
}

Tensor Tensor::from_vector(const Shape& shape, const std::vector<float>& values) {
  Tensor t = empty(shape);
  if (static_cast<int64_t>(values.size()) != t.numel())
    throw std::invalid_argument("Tensor::from_vector: " + std::to_string(values.size()) + " values for shape " +
                                shape_to_string(shape));
  std::copy(values.begin(), values.end(), t.data());
  return t;
}

Tensor Tensor::randn(const Shape& shape, Rng& rng, float mean, float stddev) {
  Tensor t = empty(shape);
  float* p = t.data();
  for (int64_t i = 0; i < t.numel(); ++i) p[i] = rng.normal(mean, stddev);
  return t;
}

Tensor Tensor::uniform(const Shape& shape, Rng& rng, float low, float high) {
  Tensor t = empty(shape);
  float* p = t.data();
  for (int64_t i = 0; i < t.numel(); ++i) p[i] = rng.uniform(low, high);
  return t;
}

namespace {
const TensorImpl& checked(const std::shared_ptr<TensorImpl>& impl) {
  if (!impl) throw std::logic_error("use of an undefined Tensor");
  return *impl;
}
}  // namespace

const Shape& Tensor::shape() const { return checked(impl_).shape; }
const Shape& Tensor::strides() const { return checked(impl_).strides; }
int64_t Tensor::dim() const { return static_cast<int64_t>(shape().size()); }
int64_t Tensor::offset() const { return checked(impl_).offset; }
const std::shared_ptr<Storage>& Tensor::storage() const { return checked(impl_).storage; }

static int64_t wrap_dim(int64_t d, int64_t rank) {
  if (d < 0) d += rank;
  if (d < 0 || d >= rank)
    throw std::out_of_range("dimension " + std::to_string(d) + " out of range for rank " + std::to_string(rank));
  return d;
}

int64_t Tensor::size(int64_t d) const { return shape()[wrap_dim(d, dim())]; }
int64_t Tensor::stride(int64_t d) const { return strides()[wrap_dim(d, dim())]; }
int64_t Tensor::numel() const { return shape_numel(shape()); }

bool Tensor::is_contiguous() const {
  const auto& sh = shape();
  const auto& st = strides();
  int64_t expected = 1;
  for (size_t i = sh.size(); i-- > 0;) {
    if (sh[i] != 1 && st[i] != expected) return false;
    expected *= sh[i];
  }
  return true;
}

float* Tensor::data() { return checked(impl_).storage->data() + impl_->offset; }
const float* Tensor::data() const { return checked(impl_).storage->data() + impl_->offset; }

static int64_t linear_index(const Tensor& t, std::initializer_list<int64_t> index) {
  if (static_cast<int64_t>(index.size()) != t.dim())
    throw std::invalid_argument("Tensor::at: " + std::to_string(index.size()) + " indices for rank " +
                                std::to_string(t.dim()));
  int64_t off = 0, d = 0;
  for (int64_t i : index) {
    if (i < 0 || i >= t.shape()[d]) throw std::out_of_range("Tensor::at: index out of range");
    off += i * t.strides()[d++];
  }
  return off;
}

float& Tensor::at(std::initializer_list<int64_t> index) { return data()[linear_index(*this, index)]; }
float Tensor::at(std::initializer_list<int64_t> index) const { return data()[linear_index(*this, index)]; }

float Tensor::item() const {
  if (numel() != 1) throw std::invalid_argument("Tensor::item on a tensor of shape " + shape_to_string(shape()));
  return data()[0];
}

namespace {
// Visits every element in logical order, calling f(storage offset relative to data()).
template <class F>
void for_each_offset(const Shape& shape, const Shape& strides, F&& f) {
  const int64_t n = shape_numel(shape);
  if (n == 0) return;
  std::vector<int64_t> idx(shape.size(), 0);
  int64_t off = 0;
  for (int64_t i = 0; i < n; ++i) {
    f(i, off);
    for (size_t d = shape.size(); d-- > 0;) {
      if (++idx[d] < shape[d]) {
        off += strides[d];
        break;
      }
      off -= strides[d] * (shape[d] - 1);
      idx[d] = 0;
    }
  }
}
}  // namespace

std::vector<float> Tensor::to_vector() const {
  std::vector<float> out(static_cast<size_t>(numel()));
  const float* p = data();
  if (is_contiguous()) {
    std::copy(p, p + out.size(), out.begin());
  } else {
    for_each_offset(shape(), strides(), [&](int64_t i, int64_t off) { out[i] = p[off]; });
  }
  return out;
}

Tensor Tensor::clone() const {
  Tensor t = empty(shape());
  float* dst = t.data();
  const float* src = data();
  if (is_contiguous()) {
    std::memcpy(dst, src, sizeof(float) * numel());
  } else {
    for_each_offset(shape(), strides(), [&](int64_t i, int64_t off) { dst[i] = src[off]; });
  }
  return t;
}

Tensor Tensor::contiguous() const {
  if (is_contiguous()) return *this;
  Tensor out = detach().clone();
  if (requires_grad() && grad_mode_enabled()) {
    Tensor self = *this;
    record_op("contiguous", {self}, out, [self](const Tensor& g) { accumulate_grad(self, g); });
  }
  return out;
}

Tensor Tensor::detach() const {
  const auto& i = checked(impl_);
  return make(i.storage, i.offset, i.shape, i.strides);
}

Tensor Tensor::view(const Shape& new_shape) const {
  if (!is_contiguous()) throw std::invalid_argument("Tensor::view needs a contiguous tensor");
  if (shape_numel(new_shape) != numel())
    throw std::invalid_argument("Tensor::view: cannot view " + shape_to_string(shape()) + " as " +
                                shape_to_string(new_shape));
  return make(impl_->storage, impl_->offset, new_shape, contiguous_strides(new_shape));
}

void Tensor::copy_(const Tensor& src) {
  check_same_shape(*this, src, "Tensor::copy_");
  float* dst = data();
  if (is_contiguous() && src.is_contiguous()) {
    std::memmove(dst, src.data(), sizeof(float) * numel());
    return;
  }
  const std::vector<float> values = src.to_vector();
  for_each_offset(shape(), strides(), [&](int64_t i, int64_t off) { dst[off] = values[i]; });
}

void Tensor::fill_(float value) {
  float* dst = data();
  if (is_contiguous()) {
    std::fill_n(dst, numel(), value);
  } else {
    for_each_offset(shape(), strides(), [&](int64_t, int64_t off) { dst[off] = value; });
  }
}

bool Tensor::requires_grad() const { return checked(impl_).requires_grad; }

Tensor& Tensor::set_requires_grad(bool on) {
  checked(impl_);
  impl_->requires_grad = on;
  return *this;
}

Tensor Tensor::grad() const { return checked(impl_).grad; }

void Tensor::set_grad(const Tensor& g) {
  checked(impl_);
  impl_->grad = g;
}

void Tensor::zero_grad() {
  checked(impl_);
  impl_->grad = Tensor();
}

void Tensor::backward() const { omniloc::backward(*this); }

}  // namespace omniloc
