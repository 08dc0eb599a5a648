#include "localization/visual_map.h"

#include <omp.h>

#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "engine/kernels/distance.h"
#include "engine/safetensors.h"

namespace omniloc {

uint64_t fnv1a64(const void* data, size_t size, uint64_t h) {
  const auto* p = static_cast<const uint8_t*>(data);
  for (size_t i = 0; i < size; ++i) {
    h ^= p[i];
    h *= 0x100000001b3ULL;
  }
  return h;
}

std::string fnv1a64_hex(const void* data, size_t size, uint64_t seed) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016" PRIx64, fnv1a64(data, size, seed));
  return buf;
}

VisualMap::VisualMap(std::string arch, std::string model_fingerprint, int64_t descriptor_size,
                     std::vector<std::string> room_names)
    : arch_(std::move(arch)),
      fingerprint_(std::move(model_fingerprint)),
      dim_(descriptor_size),
      room_names_(std::move(room_names)) {
  if (dim_ <= 0) throw std::invalid_argument("VisualMap: descriptor size must be positive");
  by_room_.resize(room_names_.size());
}

void VisualMap::add(const MapEntry& entry, const float* descriptor) {
  if (entry.room < 0 || entry.room >= static_cast<int>(room_names_.size()))
    throw std::invalid_argument("VisualMap::add: room index " + std::to_string(entry.room) + " out of range for " +
                                entry.image);
  entries_.push_back(entry);
  descriptors_.insert(descriptors_.end(), descriptor, descriptor + dim_);
  double sq = 0;
  for (int64_t i = 0; i < dim_; ++i) sq += static_cast<double>(descriptor[i]) * descriptor[i];
  squared_norms_.push_back(static_cast<float>(sq));
  by_room_[entry.room].push_back(static_cast<int64_t>(entries_.size() - 1));
}

void VisualMap::index_rooms() {
  by_room_.assign(room_names_.size(), {});
  squared_norms_.resize(entries_.size());
  for (size_t i = 0; i < entries_.size(); ++i) {
    by_room_[entries_[i].room].push_back(static_cast<int64_t>(i));
    const float* d = descriptor(i);
    double sq = 0;
    for (int64_t k = 0; k < dim_; ++k) sq += static_cast<double>(d[k]) * d[k];
    squared_norms_[i] = static_cast<float>(sq);
  }
}


MapMatch VisualMap::nearest(const float* query, int room) const {
  // Exact search (as FAISS IndexFlatL2): |q - d|^2 computed directly in double, not via |q|^2 - 2 q.d + |d|^2,
  // whose cancellation could reorder near neighbours.
  const std::vector<int64_t>* subset = nullptr;
  if (room >= 0) {
    if (room >= static_cast<int>(by_room_.size()))
      throw std::out_of_range("VisualMap::nearest: room " + std::to_string(room) + " out of range");
    subset = &by_room_[room];
  }
  const int64_t count = subset ? static_cast<int64_t>(subset->size()) : static_cast<int64_t>(entries_.size());
  thread_local std::vector<double> d2;
  d2.resize(static_cast<size_t>(count));
  double* distances = d2.data();  // the caller's: d2 is thread_local, so a worker naming it would get its own
  // Each distance is independent, so threads change no result. A room of AlexNet's map (112 x 9216 floats, 4 MB,
  // mostly from memory after the classifier's weights went through the cache) reads at ~2x the rate on two
  // threads; below 64 K floats (256 KB) the fork costs more than it saves.
#pragma omp parallel for schedule(static) if (count * dim_ >= (int64_t(1) << 16) && !omp_in_parallel())
  for (int64_t t = 0; t < count; ++t) {
    const int64_t i = subset ? (*subset)[static_cast<size_t>(t)] : t;
    // One fixed order of operations on every ISA (engine/kernels/distance.h): a near-tie between two map
    // images is decided the same way on every CPU.
    distances[t] = kernels::squared_distance_f64(query, descriptor(static_cast<size_t>(i)), dim_);
  }
  MapMatch best;
  double best_d2 = std::numeric_limits<double>::infinity();
  for (int64_t t = 0; t < count; ++t)
    if (d2[static_cast<size_t>(t)] < best_d2) {  // strict: the first of equal distances wins
      best_d2 = d2[static_cast<size_t>(t)];
      best.index = subset ? (*subset)[static_cast<size_t>(t)] : t;
    }
  if (best.index >= 0) best.distance = static_cast<float>(std::sqrt(best_d2));
  return best;
}

namespace {
template <class T>
RawTensor raw_from(const std::vector<T>& values, DType dtype, Shape shape) {
  RawTensor r;
  r.dtype = dtype;
  r.shape = std::move(shape);
  r.bytes.resize(values.size() * sizeof(T));
  if (!values.empty()) std::memcpy(r.bytes.data(), values.data(), r.bytes.size());
  return r;
}

std::string data_checksum(const SafetensorsFile& f) {
  uint64_t h = 0xcbf29ce484222325ULL;
  for (const auto& [name, t] : f.tensors) {
    h = fnv1a64(name.data(), name.size(), h);
    h = fnv1a64(t.bytes.data(), t.bytes.size(), h);
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016" PRIx64, h);
  return buf;
}
}  // namespace

void VisualMap::save(const std::string& path) const {
  const int64_t n = static_cast<int64_t>(entries_.size());
  std::vector<float> positions;
  std::vector<int32_t> rooms;
  nlohmann::json images = nlohmann::json::array();
  for (const auto& e : entries_) {
    positions.push_back(e.x);
    positions.push_back(e.y);
    rooms.push_back(e.room);
    images.push_back(e.image);
  }
  SafetensorsFile f;
  f.tensors.emplace_back("descriptors", raw_from(descriptors_, DType::F32, {n, dim_}));
  f.tensors.emplace_back("positions", raw_from(positions, DType::F32, {n, 2}));
  f.tensors.emplace_back("rooms", raw_from(rooms, DType::I32, {n}));
  f.metadata["omniloc.map_format"] = std::to_string(kFormatVersion);
  f.metadata["omniloc.arch"] = arch_;
  f.metadata["omniloc.model_fingerprint"] = fingerprint_;
  f.metadata["omniloc.room_names"] = nlohmann::json(room_names_).dump();
  f.metadata["omniloc.images"] = images.dump();
  f.metadata["omniloc.checksum"] = data_checksum(f);
  write_safetensors(path, f);
}

VisualMap VisualMap::load(const std::string& path) {
  const SafetensorsFile f = read_safetensors(path);
  auto fail = [&](const std::string& what) { return std::runtime_error("map " + path + ": " + what); };
  auto meta = [&](const char* key) {
    auto it = f.metadata.find(key);
    if (it == f.metadata.end()) throw fail(std::string("missing metadata '") + key + "' (not an omniloc map?)");
    return it->second;
  };
  const std::string version = meta("omniloc.map_format");
  if (version != std::to_string(kFormatVersion))
    throw fail("map format version " + version + ", this omniloc reads version " + std::to_string(kFormatVersion));
  if (data_checksum(f) != meta("omniloc.checksum")) throw fail("checksum mismatch: the file is corrupt");
  const RawTensor* desc = f.find("descriptors");
  const RawTensor* pos = f.find("positions");
  const RawTensor* rooms = f.find("rooms");
  if (!desc || !pos || !rooms) throw fail("missing one of the tensors descriptors, positions, rooms");
  if (desc->dtype != DType::F32 || desc->shape.size() != 2) throw fail("descriptors must be F32 [N, D]");
  const int64_t n = desc->shape[0], dim = desc->shape[1];
  if (pos->dtype != DType::F32 || pos->shape != Shape{n, 2}) throw fail("positions must be F32 [N, 2]");
  if (rooms->dtype != DType::I32 || rooms->shape != Shape{n}) throw fail("rooms must be I32 [N]");
  std::vector<std::string> room_names;
  nlohmann::json images;
  try {
    room_names = nlohmann::json::parse(meta("omniloc.room_names")).get<std::vector<std::string>>();
    images = nlohmann::json::parse(meta("omniloc.images"));
  } catch (const nlohmann::json::exception& e) {
    throw fail(std::string("bad metadata: ") + e.what());
  }
  if (!images.is_array() || static_cast<int64_t>(images.size()) != n) throw fail("image list does not match N");
  if (dim <= 0) throw fail("descriptor size must be positive");
  VisualMap m(meta("omniloc.arch"), meta("omniloc.model_fingerprint"), dim, room_names);
  const auto* p = reinterpret_cast<const float*>(pos->bytes.data());
  const auto* r = reinterpret_cast<const int32_t*>(rooms->bytes.data());
  m.entries_.reserve(n);
  for (int64_t i = 0; i < n; ++i) {
    if (r[i] < 0 || r[i] >= static_cast<int32_t>(room_names.size()))
      throw fail("entry " + std::to_string(i) + " has room index " + std::to_string(r[i]) + " out of range");
    if (!images[i].is_string()) throw fail("image names must be strings");
    m.entries_.push_back(MapEntry{images[i].get<std::string>(), r[i], p[2 * i], p[2 * i + 1]});
  }
  m.descriptors_.resize(static_cast<size_t>(n * dim));
  std::memcpy(m.descriptors_.data(), desc->bytes.data(), desc->bytes.size());
  m.index_rooms();
  return m;
}

}  // namespace omniloc
