// A read-only memory map of a whole file, so a 750 MB checkpoint is read in place rather than copied.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace omniloc::convert {

class MappedFile {
 public:
  explicit MappedFile(const std::string& path);  // throws CheckpointError naming the path
  ~MappedFile();
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  const uint8_t* data() const { return data_; }
  size_t size() const { return size_; }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  int fd_ = -1;
  const uint8_t* data_ = nullptr;
  size_t size_ = 0;
};

}  // namespace omniloc::convert
