// Zip layout (all integers little-endian):
//   local header   PK\3\4  [version, flags, method, time, date, crc, csize, usize, name_len, extra_len] name extra data
//   central entry  PK\1\2  [..., csize@20, usize@24, name_len@28, extra_len@30, comment_len@32, offset@42] name extra
//   end record     PK\5\6  [disk, cd_disk, entries_here, entries_total@10, cd_size@12, cd_offset@16, comment_len@20]
// Fields saturated at 0xFFFF / 0xFFFFFFFF are found in the ZIP64 end record (located by PK\6\7) and in each
// entry's ZIP64 extra field (id 1), which lists usize, csize, offset, disk in that order, each only if saturated.
#include "weights_converter/zip_reader.h"

#include <array>
#include <set>

#include "weights_converter/errors.h"

namespace omniloc::convert {

namespace {

constexpr uint32_t kLocalSig = 0x04034b50, kCentralSig = 0x02014b50, kEndSig = 0x06054b50;
constexpr uint32_t kZip64EndSig = 0x06064b50, kZip64LocatorSig = 0x07064b50;

uint64_t le(const uint8_t* p, int bytes) {
  uint64_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

}  // namespace

uint32_t crc32(const uint8_t* data, size_t size) {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xedb88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  uint32_t c = 0xffffffffu;
  for (size_t i = 0; i < size; ++i) c = table[(c ^ data[i]) & 0xff] ^ (c >> 8);
  return c ^ 0xffffffffu;
}

bool looks_like_zip(const uint8_t* data, size_t size) { return size >= 4 && le(data, 4) == kLocalSig; }

ZipArchive::ZipArchive(const uint8_t* data, size_t size, std::string name)
    : data_(data), size_(size), name_(std::move(name)) {
  auto fail = [&](const std::string& what) -> void { throw CheckpointError("zip " + name_ + ": " + what); };
  // Bytes [offset, offset + len) must lie inside the buffer (overflow-safe).
  auto need = [&](uint64_t offset, uint64_t len, const std::string& what) {
    if (offset > size_ || len > size_ - offset)
      fail(what + " at offset " + std::to_string(offset) + " (+" + std::to_string(len) + " bytes) lies outside the " +
           std::to_string(size_) + "-byte file: truncated or corrupt?");
  };

  if (size_ < 22) fail("file is " + std::to_string(size_) + " bytes, too short for a zip end record");
  // The end record is the last 22 bytes plus a comment of at most 65535 bytes: scan backwards for it.
  uint64_t end = UINT64_MAX;
  const uint64_t lowest = size_ > 22 + 65535 ? size_ - 22 - 65535 : 0;
  for (uint64_t pos = size_ - 22 + 1; pos-- > lowest;) {
    if (le(data_ + pos, 4) == kEndSig && pos + 22 + le(data_ + pos + 20, 2) == size_) {
      end = pos;
      break;
    }
  }
  if (end == UINT64_MAX) fail("no end-of-central-directory record (not a zip, or truncated)");
  uint64_t count = le(data_ + end + 10, 2);
  uint64_t cd_size = le(data_ + end + 12, 4);
  uint64_t cd_offset = le(data_ + end + 16, 4);
  if (le(data_ + end + 4, 2) != 0 || le(data_ + end + 6, 2) != 0) fail("multi-disk archives are not supported");
  if (count == 0xffff || cd_size == 0xffffffffu || cd_offset == 0xffffffffu) {
    if (end < 20 || le(data_ + end - 20, 4) != kZip64LocatorSig) fail("ZIP64 fields used but no ZIP64 locator");
    const uint64_t rec = le(data_ + end - 20 + 8, 8);
    need(rec, 56, "ZIP64 end record");
    if (le(data_ + rec, 4) != kZip64EndSig) fail("bad ZIP64 end record signature");
    count = le(data_ + rec + 32, 8);
    cd_size = le(data_ + rec + 40, 8);
    cd_offset = le(data_ + rec + 48, 8);
  }
  need(cd_offset, cd_size, "central directory");
  // Each central entry takes at least 46 bytes, which bounds a forged entry count.
  if (count > cd_size / 46) fail("central directory of " + std::to_string(cd_size) + " bytes cannot hold " +
                                 std::to_string(count) + " entries");

  std::set<std::string> names;
  uint64_t pos = cd_offset;
  const uint64_t cd_end = cd_offset + cd_size;
  entries_.reserve(count);
  for (uint64_t i = 0; i < count; ++i) {
    const std::string at = "central entry " + std::to_string(i);
    if (pos + 46 > cd_end) fail(at + " runs past the central directory");
    const uint8_t* c = data_ + pos;
    if (le(c, 4) != kCentralSig) fail(at + ": bad signature");
    const uint64_t flags = le(c + 8, 2), method = le(c + 10, 2);
    uint64_t csize = le(c + 20, 4), usize = le(c + 24, 4);
    const uint64_t name_len = le(c + 28, 2), extra_len = le(c + 30, 2), comment_len = le(c + 32, 2);
    uint64_t local = le(c + 42, 4);
    const uint64_t disk = le(c + 34, 2);
    if (pos + 46 + name_len + extra_len + comment_len > cd_end) fail(at + ": name/extra/comment run past the directory");
    ZipEntry e;
    e.name.assign(reinterpret_cast<const char*>(c + 46), name_len);
    e.crc32 = static_cast<uint32_t>(le(c + 16, 4));
    const std::string what = "entry '" + e.name + "'";
    // ZIP64 extra field.
    const uint8_t* x = c + 46 + name_len;
    for (uint64_t off = 0; off + 4 <= extra_len;) {
      const uint64_t id = le(x + off, 2), len = le(x + off + 2, 2);
      if (off + 4 + len > extra_len) fail(what + ": extra field runs past its area");
      if (id == 1) {
        const uint8_t* z = x + off + 4;
        uint64_t used = 0;
        auto take = [&](uint64_t& field, uint64_t saturated) {
          if (field != saturated) return;
          if (used + 8 > len) fail(what + ": ZIP64 extra field too short");
          field = le(z + used, 8);
          used += 8;
        };
        take(usize, 0xffffffffu);
        take(csize, 0xffffffffu);
        take(local, 0xffffffffu);
      }
      off += 4 + len;
    }
    if (disk != 0 && disk != 0xffff) fail(what + ": multi-disk archives are not supported");
    if (flags & 1u) fail(what + " is encrypted");
    if (method != 0)
      fail(what + " is compressed (method " + std::to_string(method) +
           "); only stored entries are supported, as torch.save writes them");
    if (csize != usize) fail(what + ": stored entry with compressed size " + std::to_string(csize) +
                             " != size " + std::to_string(usize));
    need(local, 30, what + " local header");
    const uint8_t* l = data_ + local;
    if (le(l, 4) != kLocalSig) fail(what + ": bad local header signature at offset " + std::to_string(local));
    const uint64_t lname = le(l + 26, 2), lextra = le(l + 28, 2);
    need(local + 30, lname, what + " local header name");
    if (lname != name_len || std::string(reinterpret_cast<const char*>(l + 30), lname) != e.name)
      fail(what + ": local header name differs from the central directory");
    e.data_offset = local + 30 + lname + lextra;
    e.size = usize;
    need(e.data_offset, e.size, what + " data");
    if (!names.insert(e.name).second) fail("duplicate entry name '" + e.name + "'");
    entries_.push_back(std::move(e));
    pos += 46 + name_len + extra_len + comment_len;
  }
}

const ZipEntry* ZipArchive::find(const std::string& name) const {
  for (const auto& e : entries_)
    if (e.name == name) return &e;
  return nullptr;
}

std::span<const uint8_t> ZipArchive::read(const ZipEntry& e) const {
  const uint8_t* p = data_ + e.data_offset;
  if (crc32(p, e.size) != e.crc32)
    throw CheckpointError("zip " + name_ + ": entry '" + e.name + "' fails its CRC-32 check (corrupt file)");
  return {p, static_cast<size_t>(e.size)};
}

}  // namespace omniloc::convert
