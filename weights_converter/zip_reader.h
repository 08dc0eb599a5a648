// A reader for the zip archives torch.save writes (PKZIP APPNOTE 6.3: end of central directory, ZIP64 end
// record and extra field, central and local headers). Only stored entries (method 0) are supported, because
// torch never compresses and no inflate dependency is allowed; a compressed or encrypted entry is refused with
// an error naming it. Every offset and size is checked against the buffer, duplicate names are refused, and
// each entry's CRC-32 is verified when its bytes are requested.
//
//   ZipArchive zip(map.data(), map.size(), path);
//   const ZipEntry* e = zip.find("archive/data.pkl");
//   std::span<const uint8_t> bytes = zip.read(*e);   // points into the buffer, no copy
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace omniloc::convert {

struct ZipEntry {
  std::string name;
  uint64_t data_offset = 0;  // where the stored bytes begin in the buffer
  uint64_t size = 0;
  uint32_t crc32 = 0;
};

class ZipArchive {
 public:
  // Parses the directory; throws CheckpointError (naming `name_for_errors`) on any inconsistency.
  ZipArchive(const uint8_t* data, size_t size, std::string name_for_errors);

  const std::vector<ZipEntry>& entries() const { return entries_; }
  const ZipEntry* find(const std::string& name) const;
  // The entry's bytes, after checking its CRC-32.
  std::span<const uint8_t> read(const ZipEntry& entry) const;
  const std::string& name() const { return name_; }

 private:
  const uint8_t* data_;
  size_t size_;
  std::string name_;
  std::vector<ZipEntry> entries_;
};

bool looks_like_zip(const uint8_t* data, size_t size);
uint32_t crc32(const uint8_t* data, size_t size);

}  // namespace omniloc::convert
