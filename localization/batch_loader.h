// Decodes and batches training images on background threads, so the compute threads never wait for JPEG
// decoding. Decoded images are cached (uint8) after their first use when the set fits the cache budget, since
// every epoch revisits the same files.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "engine/tensor.h"
#include "imaging/image.h"

namespace omniloc {

struct LabeledImage {
  std::string path;
  int label = 0;
};

struct Batch {
  Tensor images;                // [B, 3, H, W]
  std::vector<int64_t> labels;  // B
  std::vector<size_t> indices;  // positions in the sample list
};

struct LoaderOptions {
  int height = 128, width = 512;       // network input; images of another size are resized (bilinear)
  Normalization normalization = Normalization::None;
  int threads = 2;                     // decoding threads
  int prefetch = 3;                    // batches decoded ahead
  size_t cache_bytes = size_t(3) << 30;  // keep decoded images while the set fits in this budget
};

// Decodes one file into the network's input geometry (shared with inference so both see the same pixels).
Image load_network_image(const std::string& path, int width, int height);

class BatchLoader {
 public:
  BatchLoader(std::vector<LabeledImage> samples, LoaderOptions options);
  ~BatchLoader();
  BatchLoader(const BatchLoader&) = delete;
  BatchLoader& operator=(const BatchLoader&) = delete;

  // Starts an epoch over `order` (indices into the samples) cut into batches of `batch_size` (the last may be
  // smaller). Call next() until it returns false. Starting a new epoch cancels the previous one.
  void start_epoch(const std::vector<size_t>& order, int batch_size);
  bool next(Batch& batch);  // rethrows a decoding error (naming the file) on the calling thread

  size_t size() const { return samples_.size(); }
  const std::vector<LabeledImage>& samples() const { return samples_; }

 private:
  void worker();
  void stop_workers();
  const Image& image(size_t index, Image& scratch);

  std::vector<LabeledImage> samples_;
  LoaderOptions options_;
  bool use_cache_ = false;
  std::vector<std::unique_ptr<Image>> cache_;
  std::vector<std::once_flag> cache_once_;

  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<std::vector<size_t>> batches_;  // the epoch's batches (indices)
  size_t next_to_build_ = 0;                  // next batch a worker will take
  size_t next_to_return_ = 0;                 // next batch next() returns
  std::vector<std::unique_ptr<Batch>> ready_;  // slot per batch
  std::exception_ptr error_;
  uint64_t generation_ = 0;
  bool stopping_ = false;
  std::vector<std::thread> workers_;
};

}  // namespace omniloc
