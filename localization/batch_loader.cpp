#include "localization/batch_loader.h"

#include <algorithm>
#include <filesystem>
#include <stdexcept>

#include "imaging/resize.h"

namespace omniloc {

Image load_network_image(const std::string& path, int width, int height) {
  Image img = read_image(path);
  if (img.width != width || img.height != height) img = resize_bilinear(img, width, height);
  return img;
}

BatchLoader::BatchLoader(std::vector<LabeledImage> samples, LoaderOptions options)
    : samples_(std::move(samples)), options_(options), cache_once_(samples_.size()) {
  if (options_.threads < 1) options_.threads = 1;
  if (options_.prefetch < 1) options_.prefetch = 1;
  // The cache holds images at the network's input size, so its size is known before decoding anything.
  const size_t per_image = static_cast<size_t>(options_.width) * options_.height * 3;
  use_cache_ = per_image * samples_.size() <= options_.cache_bytes;
  if (use_cache_) cache_.resize(samples_.size());
  for (int i = 0; i < options_.threads; ++i) workers_.emplace_back([this] { worker(); });
}

BatchLoader::~BatchLoader() { stop_workers(); }

void BatchLoader::stop_workers() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  for (auto& t : workers_)
    if (t.joinable()) t.join();
  workers_.clear();
}

const Image& BatchLoader::image(size_t index, Image& scratch) {
  const auto& s = samples_[index];
  if (!use_cache_) {
    scratch = load_network_image(s.path, options_.width, options_.height);
    return scratch;
  }
  std::call_once(cache_once_[index], [&] {
    cache_[index] = std::make_unique<Image>(load_network_image(s.path, options_.width, options_.height));
  });
  return *cache_[index];
}

void BatchLoader::start_epoch(const std::vector<size_t>& order, int batch_size) {
  if (batch_size < 1) throw std::invalid_argument("BatchLoader: batch size must be at least 1");
  for (size_t i : order)
    if (i >= samples_.size()) throw std::out_of_range("BatchLoader: sample index out of range");
  std::lock_guard<std::mutex> lock(mutex_);
  ++generation_;
  batches_.clear();
  for (size_t b = 0; b < order.size(); b += static_cast<size_t>(batch_size))
    batches_.emplace_back(order.begin() + b, order.begin() + std::min(order.size(), b + batch_size));
  ready_.clear();
  ready_.resize(batches_.size());
  next_to_build_ = next_to_return_ = 0;
  error_ = nullptr;
  cv_.notify_all();
}

void BatchLoader::worker() {
  Image scratch;
  for (;;) {
    std::vector<size_t> indices;
    size_t slot;
    uint64_t generation;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [&] {
        return stopping_ || (next_to_build_ < batches_.size() &&
                             next_to_build_ < next_to_return_ + static_cast<size_t>(options_.prefetch));
      });
      if (stopping_) return;
      slot = next_to_build_++;
      indices = batches_[slot];
      generation = generation_;
    }
    auto batch = std::make_unique<Batch>();
    std::exception_ptr error;
    try {
      const int64_t b = static_cast<int64_t>(indices.size());
      batch->images = Tensor::empty({b, 3, options_.height, options_.width});
      const size_t plane = static_cast<size_t>(3) * options_.height * options_.width;
      for (int64_t i = 0; i < b; ++i) {
        const Image& img = image(indices[i], scratch);
        image_to_tensor_into(img, options_.normalization, batch->images.data() + i * plane);
        batch->labels.push_back(samples_[indices[i]].label);
      }
      batch->indices = indices;
    } catch (...) {
      error = std::current_exception();
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (generation != generation_) continue;
      if (error && !error_) error_ = error;
      ready_[slot] = std::move(batch);
    }
    cv_.notify_all();
  }
}

bool BatchLoader::next(Batch& out) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (next_to_return_ >= batches_.size()) return false;
  cv_.wait(lock, [&] { return error_ || ready_[next_to_return_] != nullptr; });
  if (error_) std::rethrow_exception(error_);
  out = std::move(*ready_[next_to_return_]);
  ready_[next_to_return_].reset();
  ++next_to_return_;
  lock.unlock();
  cv_.notify_all();
  return true;
}

}  // namespace omniloc
