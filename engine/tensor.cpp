#include "engine/tensor.h"

#include <sys/mman.h>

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
#include "engine/page_memory.h"
#include "engine/random.h"
#include "engine/small_block_pool.h"
#include "engine/storage_arena.h"

namespace omniloc {

// ---- Shape: a small vector with 8 inline dimensions ----------------------------------------------------

int64_t& Shape::at(size_t i) {
  if (i >= size_) throw std::out_of_range("Shape::at: index " + std::to_string(i) + " of " + std::to_string(size_));
  return data_[i];
}

int64_t Shape::at(size_t i) const { return const_cast<Shape*>(this)->at(i); }

void Shape::reserve(size_t n) {
  if (n <= capacity_) return;
  if (n > UINT32_MAX) throw std::length_error("Shape: too many dimensions");
  auto* grown = new int64_t[n];
  std::copy(data_, data_ + size_, grown);
  release();
  data_ = grown;
  capacity_ = static_cast<uint32_t>(n);
}

void Shape::resize(size_t n, int64_t value) {
  reserve(n);
  for (size_t i = size_; i < n; ++i) data_[i] = value;
  size_ = static_cast<uint32_t>(n);
}

void Shape::assign(size_t n, int64_t value) {
  clear();
  resize(n, value);
}

Shape::iterator Shape::insert(const_iterator pos, size_t n, int64_t value) {
  const Shape values(n, value);
  return insert_values(pos, values.data(), values.size());
}

Shape::iterator Shape::insert_values(const_iterator pos, const int64_t* values, size_t n) {
  const size_t at = static_cast<size_t>(pos - data_);
  if (size_ + n > capacity_) reserve(std::max<size_t>(size_ + n, 2 * capacity_));
  std::copy_backward(data_ + at, data_ + size_, data_ + size_ + n);
  std::copy(values, values + n, data_ + at);
  size_ += static_cast<uint32_t>(n);
  return data_ + at;
}

Shape::iterator Shape::erase(const_iterator first, const_iterator last) {
  const size_t a = static_cast<size_t>(first - data_), b = static_cast<size_t>(last - data_);
  std::copy(data_ + b, data_ + size_, data_ + a);
  size_ -= static_cast<uint32_t>(b - a);
  return data_ + a;
}

void Shape::release() {
  if (data_ != inline_) delete[] data_;
  data_ = inline_;
  capacity_ = kInline;
}

void Shape::take(Shape& other) noexcept {
  if (other.data_ == other.inline_) {
    data_ = inline_;
    capacity_ = kInline;
    std::copy(other.inline_, other.inline_ + other.size_, inline_);
  } else {
    data_ = other.data_;
    capacity_ = other.capacity_;
    other.data_ = other.inline_;
    other.capacity_ = kInline;
  }
  size_ = other.size_;
  other.size_ = 0;
}

bool operator==(const Shape& a, const Shape& b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin());
}

bool operator<(const Shape& a, const Shape& b) {
  return std::lexicographical_compare(a.begin(), a.end(), b.begin(), b.end());
}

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

// A freed block is kept on a per-capacity LIFO stack threaded through the blocks themselves (the first bytes
// of a free block hold the next one), so freeing and reusing a buffer allocates nothing, not even a list
// node. Stacks are never erased: once a capacity has been seen, its map entry stays.
struct StorageCache {
  std::mutex mutex;
  std::map<size_t, float*> free_blocks;  // capacity (floats) -> most recently freed block of that capacity
  size_t cached_bytes = 0;
  std::atomic<size_t> bytes_in_use{0};
  std::atomic<size_t> bytes_peak{0};
  // Caching every size would pin memory forever after a big model; cap what we keep.
  static constexpr size_t kMaxCachedBytes = size_t(2) << 30;  // the default of max_cached_bytes

  static float*& next_of(float* block) { return *reinterpret_cast<float**>(block); }
  float* pop(size_t capacity) {
    const auto it = free_blocks.find(capacity);
    if (it == free_blocks.end() || !it->second) return nullptr;
    float* block = it->second;
    it->second = next_of(block);
    return block;
  }
  void push(size_t capacity, float* block) {
    float*& head = free_blocks[capacity];
    next_of(block) = head;
    head = block;
  }
  // Caller holds the mutex. For a miss of a mapped-size block (capacity floats): the smallest cached larger
  // block, its tail unmapped, or null. A training step frees activations of one set of sizes and allocates
  // others (gradients, the next stage's shapes); without this, every size ever freed stayed cached and the
  // cache doubled the step's peak (MobileNetV3-L batch 16: 546 MiB cached beside 405 MiB live).
  float* take_larger(size_t capacity, size_t* bytes_released);
  // Caller holds the mutex. Frees cached blocks, largest first, until `bytes` are freed or kKeepCachedBytes
  // remain cached: a miss that must map a new block gives back as much memory first.
  size_t evict(size_t bytes);
  static constexpr size_t kKeepCachedBytes = size_t(32) << 20;
  // Experimental knobs for A/B (environment, read once): OMNILOC_STORAGE_CACHE_MIB caps the cached bytes
  // (default 2048), OMNILOC_STORAGE_TRIM=1 turns on take_larger / evict on a miss.
  size_t max_cached_bytes = env_size("OMNILOC_STORAGE_CACHE_MIB", kMaxCachedBytes >> 20) << 20;
  bool trim_on_miss = env_size("OMNILOC_STORAGE_TRIM", 0) != 0;
  static size_t env_size(const char* name, size_t fallback) {
    const char* v = std::getenv(name);
    return v && *v ? static_cast<size_t>(std::strtoull(v, nullptr, 10)) : fallback;
  }

  // Blocks from kMapThresholdBytes up come from the arena (storage_arena.h), unless OMNILOC_STORAGE_ARENA=0
  // (the per-size cache above then keeps them, for A/B) or the reservation was refused. The cache's knobs
  // above then apply to the small blocks only.
  StorageArena* arena = make_arena();
  // The arena's live and resident free bytes, published after every arena call (read without the mutex).
  std::atomic<size_t> arena_bytes{0};
  // Bytes of live storages (capacities), wherever they come from, and their peak since the last reset.
  std::atomic<size_t> live_bytes{0};
  std::atomic<size_t> live_peak{0};
  static StorageArena* make_arena() {
    if (env_size("OMNILOC_STORAGE_ARENA", 1) == 0) return nullptr;
    // Address space only: a quarter of a TiB, less if the kernel (ulimit -v) refuses.
    for (size_t reserve = size_t(256) << 30; reserve >= (size_t(1) << 30); reserve /= 4) {
      auto* a = new StorageArena(reserve, !std::getenv("OMNILOC_NO_THP"));
      if (a->valid()) return a;
      delete a;
    }
    return nullptr;
  }
  void publish_arena() { arena_bytes.store(arena->live_bytes() + arena->resident_free_bytes()); }
};

StorageCache& cache() {
  static StorageCache* c = new StorageCache();  // leaked on purpose: storages may die during static teardown
  return *c;
}

// Large blocks (weights, big activations) are mapped from the kernel directly and unmapped when freed, so
// memory given back (weights released for inference) leaves the process at once. Through malloc they would
// stay in its heap as free chunks, and raise glibc's mmap threshold so that other large buffers (packed
// weight panels) come from that fragmented heap too.
constexpr size_t kMapThresholdBytes = size_t(64) << 10;

// From 2 MiB up the mapping is 2 MiB-aligned and advised for transparent huge pages (page_memory.h): a fresh
// 4 KiB page costs ~11 us to fault in on this kind of VM, which a training step pays for every activation block
// beyond what the cache keeps.
float* allocate_block(size_t bytes) {
  if (bytes >= kMapThresholdBytes) return static_cast<float*>(map_pages(bytes));  // page-aligned
  void* p = std::aligned_alloc(kAlignment, (bytes + kAlignment - 1) / kAlignment * kAlignment);
  if (!p) throw std::bad_alloc();
  return static_cast<float*>(p);
}

void free_block(float* p, size_t bytes) {
  if (bytes >= kMapThresholdBytes) unmap_pages(p, bytes);
  else std::free(p);
}

float* StorageCache::take_larger(size_t capacity, size_t* bytes_released) {
  *bytes_released = 0;
  for (auto it = free_blocks.upper_bound(capacity); it != free_blocks.end(); ++it) {
    if (!it->second) continue;
    float* block = it->second;
    it->second = next_of(block);
    cached_bytes -= it->first * sizeof(float);
    // Capacities of mapped blocks are multiples of 1024 floats (bucket_capacity), so the tail is whole pages.
    const size_t tail = (it->first - capacity) * sizeof(float);
    if (tail > 0) ::munmap(block + capacity, tail);
    *bytes_released = tail;
    return block;
  }
  return nullptr;
}

size_t StorageCache::evict(size_t bytes) {
  size_t freed = 0;
  for (auto it = free_blocks.rbegin(); it != free_blocks.rend() && freed < bytes; ++it) {
    while (it->second && freed < bytes && cached_bytes > kKeepCachedBytes) {
      float* block = it->second;
      it->second = next_of(block);
      const size_t b = it->first * sizeof(float);
      free_block(block, b);
      cached_bytes -= b;
      freed += b;
    }
  }
  return freed;
}

// Round up so that near-equal sizes share blocks: 1/8 granularity within each power of two.
size_t bucket_capacity(size_t numel) {
  if (numel <= 16) return 16;
  size_t p = 1;
  while (p < numel) p <<= 1;
  const size_t step = std::max<size_t>(p / 16, 16);
  return (numel + step - 1) / step * step;
}

void raise_to(std::atomic<size_t>& peak, size_t now) {
  size_t p = peak.load();
  while (now > p && !peak.compare_exchange_weak(p, now)) {
  }
}

void note_allocated(size_t bytes) {
  auto& c = cache();
  raise_to(c.bytes_peak, c.bytes_in_use.fetch_add(bytes) + bytes + c.arena_bytes.load());
}

void note_live(size_t bytes) {
  auto& c = cache();
  raise_to(c.live_peak, c.live_bytes.fetch_add(bytes) + bytes);
}

}  // namespace

Storage::Storage(size_t numel) : numel_(numel) {
  auto& c = cache();
  if (c.arena && numel * sizeof(float) >= kMapThresholdBytes) {
    capacity_ = StorageArena::rounded(numel * sizeof(float)) / sizeof(float);
    std::lock_guard<std::mutex> lock(c.mutex);
    if (void* block = c.arena->allocate(capacity_ * sizeof(float))) {
      data_ = static_cast<float*>(block);
      c.publish_arena();
      raise_to(c.bytes_peak, c.bytes_in_use.load() + c.arena_bytes.load());
      note_live(capacity_ * sizeof(float));
      return;
    }
    // The reservation is full: this block is mapped on its own, as without the arena.
  }
  capacity_ = bucket_capacity(numel);
  {
    std::lock_guard<std::mutex> lock(c.mutex);
    // The most recently freed block of this size: it is the likeliest to be still in cache, so a layer writes
    // its output into lines the last layers just used.
    if (float* block = c.pop(capacity_)) {
      data_ = block;
      c.cached_bytes -= capacity_ * sizeof(float);
      note_live(capacity_ * sizeof(float));
      return;
    }
    if (c.trim_on_miss && capacity_ * sizeof(float) >= kMapThresholdBytes) {
      size_t released = 0;
      if (float* block = c.take_larger(capacity_, &released)) {
        data_ = block;
        c.bytes_in_use -= released;
        note_live(capacity_ * sizeof(float));
        return;
      }
      c.bytes_in_use -= c.evict(capacity_ * sizeof(float));
    }
  }
  const size_t bytes = capacity_ * sizeof(float);
  data_ = allocate_block(bytes);  // may throw: counted live only once it exists
  note_allocated(bytes);
  note_live(bytes);
}

Storage::~Storage() {
  auto& c = cache();
  const size_t bytes = capacity_ * sizeof(float);
  c.live_bytes -= bytes;
  std::lock_guard<std::mutex> lock(c.mutex);
  if (c.arena && c.arena->contains(data_)) {
    c.arena->deallocate(data_, bytes, uncached_);
    c.publish_arena();
    return;
  }
  if (!uncached_ && c.cached_bytes + bytes <= c.max_cached_bytes) {
    c.push(capacity_, data_);
    c.cached_bytes += bytes;
  } else {
    free_block(data_, bytes);
    c.bytes_in_use -= bytes;
  }
}

void release_cached_storage() {
  auto& c = cache();
  std::lock_guard<std::mutex> lock(c.mutex);
  for (auto& [cap, head] : c.free_blocks) {
    while (float* p = head) {
      head = StorageCache::next_of(p);
      free_block(p, cap * sizeof(float));
      c.bytes_in_use -= cap * sizeof(float);
    }
  }
  c.cached_bytes = 0;
  if (c.arena) {
    c.arena->release_free_pages();
    c.publish_arena();
  }
}

size_t storage_bytes_in_use() { return cache().bytes_in_use.load() + cache().arena_bytes.load(); }
size_t storage_bytes_cached() {
  auto& c = cache();
  std::lock_guard<std::mutex> lock(c.mutex);
  return c.cached_bytes + (c.arena ? c.arena->resident_free_bytes() : 0);
}
size_t storage_bytes_peak() { return cache().bytes_peak.load(); }
size_t storage_bytes_live() { return cache().live_bytes.load(); }
size_t storage_bytes_live_peak() { return cache().live_peak.load(); }
void reset_storage_peak() {
  auto& c = cache();
  c.bytes_peak.store(storage_bytes_in_use());
  c.live_peak.store(c.live_bytes.load());
}

// ---- tensor ----------------------------------------------------------------------------------------------

Tensor Tensor::make(std::shared_ptr<Storage> storage, int64_t offset, Shape shape, Shape strides) {
  if (strides.size() != shape.size()) throw std::invalid_argument("Tensor::make: strides rank != shape rank");
  Tensor t;
  t.impl_ = std::allocate_shared<TensorImpl>(detail::PoolAllocator<TensorImpl>());
  t.impl_->storage = std::move(storage);
  t.impl_->offset = offset;
  t.impl_->shape = std::move(shape);
  t.impl_->strides = std::move(strides);
  return t;
}

Tensor Tensor::empty(const Shape& shape) {
  const int64_t n = shape_numel(shape);
  return make(std::allocate_shared<Storage>(detail::PoolAllocator<Storage>(), static_cast<size_t>(n)), 0, shape,
              contiguous_strides(shape));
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
  for (int64_t i = 0, n = t.numel(); i < n; ++i) p[i] = rng.normal(mean, stddev);
  return t;
}

Tensor Tensor::uniform(const Shape& shape, Rng& rng, float low, float high) {
  Tensor t = empty(shape);
  float* p = t.data();
  for (int64_t i = 0, n = t.numel(); i < n; ++i) p[i] = rng.uniform(low, high);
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

namespace {
[[noreturn]] void fail_released(const TensorImpl& impl) {
  throw std::logic_error("the data of this " + shape_to_string(impl.shape) +
                         " tensor was released: the model was prepared for inference only "
                         "(its plain weights are replaced by packed ones); load it again to train or export it");
}
}  // namespace

float* Tensor::data() {
  const TensorImpl& i = checked(impl_);
  if (!i.storage) fail_released(i);
  return i.storage->data() + i.offset;
}
const float* Tensor::data() const { return const_cast<Tensor*>(this)->data(); }

void Tensor::release_storage() {
  TensorImpl& i = const_cast<TensorImpl&>(checked(impl_));
  if (i.storage) i.storage->free_to_system_when_done();
  i.storage.reset();
}

bool Tensor::has_storage() const { return checked(impl_).storage != nullptr; }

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
  Shape idx(shape.size(), 0);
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
    // Only the route for the gradient: the strided source's values are not needed by the backward.
    const GradTarget self(*this);
    record_op("contiguous", out, [self](const Tensor& g) { accumulate_grad(self, g); });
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

const std::shared_ptr<AutogradSlot>& TensorImpl::autograd_slot() {
  if (!autograd) autograd = std::make_shared<AutogradSlot>();
  return autograd;
}

Tensor& Tensor::set_requires_grad(bool on) {
  checked(impl_);
  impl_->requires_grad = on;
  if (on) impl_->autograd_slot();
  return *this;
}

Tensor Tensor::grad() const {
  const TensorImpl& impl = checked(impl_);
  return impl.autograd ? impl.autograd->grad : Tensor();
}

void Tensor::set_grad(const Tensor& g) {
  checked(impl_);
  impl_->autograd_slot()->grad = g;
}

void Tensor::zero_grad() {
  checked(impl_);
  if (impl_->autograd) impl_->autograd->grad = Tensor();
}

void Tensor::backward() const { omniloc::backward(*this); }

}  // namespace omniloc
