// The visual map: one global descriptor per map image with its position, room and file name.
//
// A map is built once (`omniloc map`) and queried for ever. It is stored as a standard .safetensors file
// (tensors "descriptors" [N, D] F32, "positions" [N, 2] F32, "rooms" [N] I32; __metadata__ with the format
// version, the room names, the image names, the architecture and the fingerprint of the model that built it,
// and a checksum of the tensor data), so it is validated by the same reader as the models and readable from
// Python. Loading refuses a map whose checksum does not match, and the localizer refuses a map built with
// another model.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace omniloc {

struct MapEntry {
  std::string image;  // path as given when the map was built
  int room = 0;       // index into VisualMap::room_names
  float x = 0, y = 0;
};

struct MapMatch {
  int64_t index = -1;      // into entries; -1 when the searched set is empty
  float distance = 0;      // Euclidean (L2) distance between descriptors
};

class VisualMap {
 public:
  static constexpr int kFormatVersion = 1;

  VisualMap() = default;
  VisualMap(std::string arch, std::string model_fingerprint, int64_t descriptor_size,
            std::vector<std::string> room_names);

  // Appends one image; `descriptor` has descriptor_size() floats.
  void add(const MapEntry& entry, const float* descriptor);

  // Exact nearest neighbour by L2 among the images of `room`, or among all images when room < 0.
  MapMatch nearest(const float* query, int room) const;

  void save(const std::string& path) const;
  static VisualMap load(const std::string& path);

  const std::string& arch() const { return arch_; }
  const std::string& model_fingerprint() const { return fingerprint_; }
  int64_t descriptor_size() const { return dim_; }
  const std::vector<std::string>& room_names() const { return room_names_; }
  const std::vector<MapEntry>& entries() const { return entries_; }
  size_t size() const { return entries_.size(); }
  const float* descriptor(size_t i) const { return descriptors_.data() + i * static_cast<size_t>(dim_); }

 private:
  void index_rooms();

  std::string arch_, fingerprint_;
  int64_t dim_ = 0;
  std::vector<std::string> room_names_;
  std::vector<MapEntry> entries_;
  std::vector<float> descriptors_;              // entries_.size() x dim_
  std::vector<float> squared_norms_;            // |d|^2 per entry, for the search
  std::vector<std::vector<int64_t>> by_room_;   // entry indices per room
};

// FNV-1a 64-bit over bytes, as 16 hex digits: the checksum of map data and the fingerprint of a model.
std::string fnv1a64_hex(const void* data, size_t size, uint64_t seed = 0xcbf29ce484222325ULL);
uint64_t fnv1a64(const void* data, size_t size, uint64_t seed = 0xcbf29ce484222325ULL);

}  // namespace omniloc
