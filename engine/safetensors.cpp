// safetensors reader and writer (format: https://github.com/huggingface/safetensors, "Format" section).
//
//   [u64 little-endian N][N bytes of JSON header][data area]
//   header: {"__metadata__": {str: str}?, name: {"dtype": "F32", "shape": [..], "data_offsets": [begin, end]}, ...}
//
// Offsets are relative to the data area. A valid file's tensors tile the data area exactly, so after sorting by
// offset each one must begin where the previous ended and the last must end at the file's end.
#include "engine/safetensors.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>

namespace omniloc {

namespace {

constexpr uint64_t kMaxHeaderBytes = 100'000'000;  // the format's limit (safetensors' MAX_HEADER_SIZE)

struct DTypeEntry {
  DType dtype;
  const char* name;
  size_t size;
};
constexpr DTypeEntry kDTypes[] = {
    {DType::F32, "F32", 4}, {DType::F16, "F16", 2}, {DType::BF16, "BF16", 2}, {DType::F64, "F64", 8},
    {DType::I64, "I64", 8}, {DType::I32, "I32", 4}, {DType::I16, "I16", 2},   {DType::I8, "I8", 1},
    {DType::U8, "U8", 1},   {DType::BOOL, "BOOL", 1},
};
static_assert(std::size(kDTypes) == static_cast<size_t>(DType::BOOL) + 1, "one table row per DType");

const DTypeEntry& entry_of(DType d) {
  for (const auto& e : kDTypes)
    if (e.dtype == d) return e;
  throw SafetensorsError("invalid DType value " + std::to_string(static_cast<int>(d)));
}

[[noreturn]] void fail(const std::string& file, const std::string& what) {
  throw SafetensorsError("safetensors " + file + ": " + what);
}

uint64_t read_u64_le(const uint8_t* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

// Reads a JSON number that must be a non-negative integer fitting in int64.
uint64_t json_non_negative_int(const nlohmann::json& v, const std::string& file, const std::string& what) {
  if (v.is_number_unsigned()) {
    const uint64_t u = v.get<uint64_t>();
    if (u > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) fail(file, what + " too large");
    return u;
  }
  if (v.is_number_integer()) fail(file, what + " is negative (" + v.dump() + ")");
  fail(file, what + " is not a non-negative integer (" + v.dump() + ")");
}

template <typename T>
T load_le(const uint8_t* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));  // x86-64 is little-endian, as the format is
  return v;
}

// Maps a whole file read-only; unmapped on destruction.
class MappedFile {
 public:
  explicit MappedFile(const std::string& path) {
    fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd_ < 0) fail(path, std::string("cannot open: ") + std::strerror(errno));
    struct stat st {};
    if (::fstat(fd_, &st) != 0) fail(path, std::string("cannot stat: ") + std::strerror(errno));
    if (!S_ISREG(st.st_mode)) fail(path, "not a regular file");
    size_ = static_cast<size_t>(st.st_size);
    if (size_ > 0) {
      void* p = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd_, 0);
      if (p == MAP_FAILED) fail(path, std::string("cannot mmap: ") + std::strerror(errno));
      data_ = static_cast<const uint8_t*>(p);
    }
  }
  ~MappedFile() {
    if (data_) ::munmap(const_cast<uint8_t*>(data_), size_);
    if (fd_ >= 0) ::close(fd_);
  }
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  const uint8_t* data() const { return data_; }
  size_t size() const { return size_; }

 private:
  int fd_ = -1;
  const uint8_t* data_ = nullptr;
  size_t size_ = 0;
};

// The JSON header text for `file`, padded with spaces to a multiple of 8 bytes (so the data area is aligned).
std::string header_text(const SafetensorsFile& file) {
  nlohmann::ordered_json header = nlohmann::ordered_json::object();
  if (!file.metadata.empty()) {
    nlohmann::ordered_json meta = nlohmann::ordered_json::object();
    for (const auto& [k, v] : file.metadata) meta[k] = v;
    header["__metadata__"] = std::move(meta);
  }
  std::set<std::string> seen;
  uint64_t offset = 0;
  for (const auto& [name, t] : file.tensors) {
    if (name == "__metadata__") throw SafetensorsError("safetensors write: a tensor may not be named __metadata__");
    if (!seen.insert(name).second) throw SafetensorsError("safetensors write: duplicate tensor name '" + name + "'");
    const uint64_t bytes = checked_byte_size(t.shape, t.dtype, name);
    if (bytes != t.bytes.size())
      throw SafetensorsError("safetensors write: tensor '" + name + "' " + dtype_name(t.dtype) + " " +
                             shape_to_string(t.shape) + " needs " + std::to_string(bytes) + " bytes but holds " +
                             std::to_string(t.bytes.size()));
    nlohmann::ordered_json e = nlohmann::ordered_json::object();
    e["dtype"] = dtype_name(t.dtype);
    e["shape"] = t.shape;
    e["data_offsets"] = {offset, offset + bytes};
    header[name] = std::move(e);
    offset += bytes;
  }
  std::string text = header.dump();
  text.append((8 - text.size() % 8) % 8, ' ');
  return text;
}

void append_u64_le(std::string& out, uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}

}  // namespace

// ---- dtypes ------------------------------------------------------------------------------------------------

const char* dtype_name(DType d) { return entry_of(d).name; }
size_t dtype_size(DType d) { return entry_of(d).size; }

DType dtype_from_name(const std::string& name) {
  for (const auto& e : kDTypes)
    if (name == e.name) return e.dtype;
  throw SafetensorsError("unknown safetensors dtype '" + name + "'");
}

uint64_t checked_byte_size(const Shape& shape, DType dtype, const std::string& what) {
  uint64_t n = dtype_size(dtype);
  for (int64_t d : shape) {
    if (d < 0) throw SafetensorsError(what + ": negative dimension in shape " + shape_to_string(shape));
    if (__builtin_mul_overflow(n, static_cast<uint64_t>(d), &n) ||
        n > static_cast<uint64_t>(std::numeric_limits<int64_t>::max()))
      throw SafetensorsError(what + ": byte size of shape " + shape_to_string(shape) + " x " + dtype_name(dtype) +
                             " overflows int64");
  }
  return n;
}

// binary16: 1 sign, 5 exponent (bias 15), 10 mantissa bits.
float half_to_float(uint16_t h) {
  const uint32_t sign = static_cast<uint32_t>(h & 0x8000u) << 16;
  const uint32_t exp = (h >> 10) & 0x1fu;
  uint32_t mant = h & 0x3ffu;
  uint32_t bits;
  if (exp == 0x1f) {
    bits = sign | 0x7f800000u | (mant << 13);  // inf / NaN (payload kept)
  } else if (exp != 0) {
    bits = sign | ((exp + 112) << 23) | (mant << 13);  // 112 = 127 - 15
  } else if (mant == 0) {
    bits = sign;
  } else {  // subnormal: value = mant * 2^-24; normalise it
    int e = -1;
    do {
      mant <<= 1;
      ++e;
    } while ((mant & 0x400u) == 0);
    bits = sign | (static_cast<uint32_t>(112 - e) << 23) | ((mant & 0x3ffu) << 13);
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

uint16_t float_to_half(float f) {
  uint32_t bits;
  std::memcpy(&bits, &f, 4);
  const uint16_t sign = static_cast<uint16_t>((bits >> 16) & 0x8000u);
  const uint32_t abs = bits & 0x7fffffffu;
  if (abs > 0x7f800000u) return static_cast<uint16_t>(sign | 0x7e00u | ((abs >> 13) & 0x3ffu));  // NaN
  if (abs >= 0x477ff000u) return static_cast<uint16_t>(sign | 0x7c00u);  // rounds to >= 65520: infinity
  if (abs < 0x38800000u) {  // below the smallest normal half (2^-14): subnormal or zero
    // value = abs_float; half subnormal unit is 2^-24. Round-to-nearest-even of value * 2^24.
    const float a = std::fabs(f) * 16777216.0f;  // exact: multiplying by a power of two
    const float r = std::nearbyint(a);            // default rounding mode: to nearest even
    return static_cast<uint16_t>(sign | static_cast<uint16_t>(r));
  }
  // Normal: rebias the exponent, round the 13 dropped mantissa bits to nearest even.
  uint32_t h = ((abs - 0x38000000u) >> 13);
  const uint32_t rest = abs & 0x1fffu;
  if (rest > 0x1000u || (rest == 0x1000u && (h & 1u))) ++h;  // may carry into the exponent: still correct
  return static_cast<uint16_t>(sign | h);
}

float bfloat16_to_float(uint16_t b) {
  const uint32_t bits = static_cast<uint32_t>(b) << 16;
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

uint16_t float_to_bfloat16(float f) {
  uint32_t bits;
  std::memcpy(&bits, &f, 4);
  if ((bits & 0x7fffffffu) > 0x7f800000u) return static_cast<uint16_t>((bits >> 16) | 0x40u);  // quiet NaN
  const uint32_t rounding = 0x7fffu + ((bits >> 16) & 1u);
  return static_cast<uint16_t>((bits + rounding) >> 16);
}

// ---- RawTensor ---------------------------------------------------------------------------------------------

int64_t RawTensor::numel() const { return shape_numel(shape); }

Tensor RawTensor::to_float_tensor() const {
  const uint64_t need = checked_byte_size(shape, dtype, "to_float_tensor");
  if (need != bytes.size())
    throw SafetensorsError("to_float_tensor: " + std::string(dtype_name(dtype)) + " " + shape_to_string(shape) +
                           " needs " + std::to_string(need) + " bytes, holds " + std::to_string(bytes.size()));
  Tensor t = Tensor::empty(shape);
  float* out = t.data();
  const int64_t n = t.numel();
  const uint8_t* p = bytes.data();
  switch (dtype) {
    case DType::F32:
      if (n > 0) std::memcpy(out, p, static_cast<size_t>(n) * 4);
      break;
    case DType::F16:
      for (int64_t i = 0; i < n; ++i) out[i] = half_to_float(load_le<uint16_t>(p + 2 * i));
      break;
    case DType::BF16:
      for (int64_t i = 0; i < n; ++i) out[i] = bfloat16_to_float(load_le<uint16_t>(p + 2 * i));
      break;
    case DType::F64:
      for (int64_t i = 0; i < n; ++i) out[i] = static_cast<float>(load_le<double>(p + 8 * i));
      break;
    case DType::I64:
      for (int64_t i = 0; i < n; ++i) out[i] = static_cast<float>(load_le<int64_t>(p + 8 * i));
      break;
    case DType::I32:
      for (int64_t i = 0; i < n; ++i) out[i] = static_cast<float>(load_le<int32_t>(p + 4 * i));
      break;
    case DType::I16:
      for (int64_t i = 0; i < n; ++i) out[i] = static_cast<float>(load_le<int16_t>(p + 2 * i));
      break;
    case DType::I8:
      for (int64_t i = 0; i < n; ++i) out[i] = static_cast<float>(static_cast<int8_t>(p[i]));
      break;
    case DType::U8:
      for (int64_t i = 0; i < n; ++i) out[i] = static_cast<float>(p[i]);
      break;
    case DType::BOOL:
      throw SafetensorsError("to_float_tensor: BOOL tensors have no float meaning");
  }
  return t;
}

RawTensor RawTensor::from_tensor(const Tensor& t) { return from_tensor(t, DType::F32); }

RawTensor RawTensor::from_tensor(const Tensor& t, DType dtype) {
  RawTensor r;
  r.dtype = dtype;
  r.shape = t.shape();
  const std::vector<float> v = t.to_vector();
  r.bytes.resize(v.size() * dtype_size(dtype));
  uint8_t* p = r.bytes.data();
  switch (dtype) {
    case DType::F32:
      if (!v.empty()) std::memcpy(p, v.data(), v.size() * 4);
      break;
    case DType::F16:
      for (size_t i = 0; i < v.size(); ++i) {
        const uint16_t h = float_to_half(v[i]);
        std::memcpy(p + 2 * i, &h, 2);
      }
      break;
    case DType::BF16:
      for (size_t i = 0; i < v.size(); ++i) {
        const uint16_t b = float_to_bfloat16(v[i]);
        std::memcpy(p + 2 * i, &b, 2);
      }
      break;
    case DType::F64:
      for (size_t i = 0; i < v.size(); ++i) {
        const double d = v[i];
        std::memcpy(p + 8 * i, &d, 8);
      }
      break;
    default:
      throw SafetensorsError(std::string("from_tensor: cannot store a float tensor as ") + dtype_name(dtype));
  }
  return r;
}

const RawTensor* SafetensorsFile::find(const std::string& name) const {
  for (const auto& [n, t] : tensors)
    if (n == name) return &t;
  return nullptr;
}

// ---- reading -----------------------------------------------------------------------------------------------

namespace {

struct IndexEntry {
  std::string name;
  DType dtype;
  Shape shape;
  uint64_t begin, end;
};

// Validates the header and the data layout; returns the metadata and the entries in data order, with
// offsets relative to *data_area. Copies no tensor bytes.
void index_safetensors(const uint8_t* data, size_t size, const std::string& file,
                       std::map<std::string, std::string>& metadata, std::vector<IndexEntry>& entries,
                       const uint8_t** data_area_out) {
  if (size < 8) fail(file, "file is " + std::to_string(size) + " bytes, shorter than the 8-byte header length");
  const uint64_t header_len = read_u64_le(data);
  if (header_len > kMaxHeaderBytes)
    fail(file, "header length " + std::to_string(header_len) + " exceeds the limit of " +
                   std::to_string(kMaxHeaderBytes) + " bytes");
  if (header_len > size - 8)
    fail(file, "header length " + std::to_string(header_len) + " exceeds the file (" + std::to_string(size) +
                   " bytes): truncated?");
  if (header_len == 0 || data[8] != '{') fail(file, "header does not start with '{'");
  const char* header_begin = reinterpret_cast<const char*>(data + 8);

  // Duplicate keys would silently overwrite each other in nlohmann::json, so the parser callback checks each
  // object's keys as they arrive.
  std::vector<std::set<std::string>> open_objects;
  std::string duplicate;
  auto on_event = [&](int /*depth*/, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
    using E = nlohmann::json::parse_event_t;
    if (event == E::object_start) {
      open_objects.emplace_back();
    } else if (event == E::object_end) {
      if (!open_objects.empty()) open_objects.pop_back();
    } else if (event == E::key && !open_objects.empty()) {
      const std::string& key = parsed.get_ref<const std::string&>();
      if (!open_objects.back().insert(key).second && duplicate.empty()) duplicate = key;
    }
    return true;
  };
  nlohmann::json header;
  try {
    header = nlohmann::json::parse(header_begin, header_begin + header_len, on_event);
  } catch (const nlohmann::json::exception& e) {
    fail(file, std::string("header is not valid JSON: ") + e.what());
  }
  if (!duplicate.empty()) fail(file, "duplicate key '" + duplicate + "' in header");
  if (!header.is_object()) fail(file, "header is not a JSON object");

  const uint64_t data_size = size - 8 - header_len;
  *data_area_out = data + 8 + header_len;
  using Entry = IndexEntry;
  for (auto it = header.begin(); it != header.end(); ++it) {
    const std::string& name = it.key();
    const nlohmann::json& v = it.value();
    if (name == "__metadata__") {
      if (!v.is_object()) fail(file, "__metadata__ is not an object");
      for (auto m = v.begin(); m != v.end(); ++m) {
        if (!m.value().is_string()) fail(file, "__metadata__ value for '" + m.key() + "' is not a string");
        metadata[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    const std::string what = "tensor '" + name + "'";
    if (!v.is_object()) fail(file, what + ": entry is not an object");
    for (auto f = v.begin(); f != v.end(); ++f)
      if (f.key() != "dtype" && f.key() != "shape" && f.key() != "data_offsets")
        fail(file, what + ": unexpected field '" + f.key() + "'");
    if (!v.contains("dtype") || !v["dtype"].is_string()) fail(file, what + ": missing or non-string dtype");
    if (!v.contains("shape") || !v["shape"].is_array()) fail(file, what + ": missing or non-array shape");
    if (!v.contains("data_offsets") || !v["data_offsets"].is_array() || v["data_offsets"].size() != 2)
      fail(file, what + ": data_offsets must be an array [begin, end]");
    Entry e;
    e.name = name;
    try {
      e.dtype = dtype_from_name(v["dtype"].get<std::string>());
    } catch (const SafetensorsError& err) {
      fail(file, what + ": " + err.what());
    }
    for (const auto& d : v["shape"])
      e.shape.push_back(static_cast<int64_t>(json_non_negative_int(d, file, what + " shape dimension")));
    e.begin = json_non_negative_int(v["data_offsets"][0], file, what + " data_offsets begin");
    e.end = json_non_negative_int(v["data_offsets"][1], file, what + " data_offsets end");
    if (e.begin > e.end)
      fail(file, what + ": data_offsets begin " + std::to_string(e.begin) + " > end " + std::to_string(e.end));
    if (e.end > data_size)
      fail(file, what + ": data_offsets end " + std::to_string(e.end) + " beyond the data area of " +
                     std::to_string(data_size) + " bytes");
    uint64_t need = 0;
    try {
      need = checked_byte_size(e.shape, e.dtype, what);
    } catch (const SafetensorsError& err) {
      fail(file, err.what());
    }
    if (need != e.end - e.begin)
      fail(file, what + ": " + dtype_name(e.dtype) + " " + shape_to_string(e.shape) + " needs " +
                     std::to_string(need) + " bytes but data_offsets span " + std::to_string(e.end - e.begin));
    entries.push_back(std::move(e));
  }

  std::stable_sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
    return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
  });
  uint64_t cursor = 0;
  for (const Entry& e : entries) {
    if (e.begin < cursor)
      fail(file, "tensor '" + e.name + "' [" + std::to_string(e.begin) + ", " + std::to_string(e.end) +
                     ") overlaps the previous tensor, which ends at " + std::to_string(cursor));
    if (e.begin > cursor)
      fail(file, "gap in the data area: bytes [" + std::to_string(cursor) + ", " + std::to_string(e.begin) +
                     ") before tensor '" + e.name + "' belong to no tensor");
    cursor = e.end;
  }
  if (cursor != data_size)
    fail(file, "data area is " + std::to_string(data_size) + " bytes but the tensors cover only " +
                   std::to_string(cursor) + " (trailing bytes belong to no tensor)");
}

}  // namespace

SafetensorsFile parse_safetensors(const uint8_t* data, size_t size, const std::string& file) {
  SafetensorsFile out;
  std::vector<IndexEntry> entries;
  const uint8_t* data_area = nullptr;
  index_safetensors(data, size, file, out.metadata, entries, &data_area);
  out.tensors.reserve(entries.size());
  for (IndexEntry& e : entries) {
    RawTensor t;
    t.dtype = e.dtype;
    t.shape = std::move(e.shape);
    t.bytes.assign(data_area + e.begin, data_area + e.end);
    out.tensors.emplace_back(std::move(e.name), std::move(t));
  }
  return out;
}

SafetensorsFile read_safetensors(const std::string& path) {
  MappedFile mapped(path);
  return parse_safetensors(mapped.data(), mapped.size(), path);
}

// ---- reading tensor by tensor from the mapping ---------------------------------------------------------------

struct SafetensorsReader::Impl {
  explicit Impl(const std::string& path) : mapped(path) {}
  MappedFile mapped;
  const uint8_t* data_area = nullptr;
};

SafetensorsReader::SafetensorsReader(const std::string& path) : impl_(std::make_unique<Impl>(path)), path_(path) {
  std::vector<IndexEntry> entries;
  index_safetensors(impl_->mapped.data(), impl_->mapped.size(), path, metadata_, entries, &impl_->data_area);
  entries_.reserve(entries.size());
  for (IndexEntry& e : entries)
    entries_.push_back(Entry{std::move(e.name), e.dtype, std::move(e.shape), e.begin, e.end - e.begin});
}

SafetensorsReader::~SafetensorsReader() = default;

const uint8_t* SafetensorsReader::bytes(const Entry& e) const { return impl_->data_area + e.offset; }

RawTensor SafetensorsReader::read(const Entry& e) const {
  RawTensor t;
  t.dtype = e.dtype;
  t.shape = e.shape;
  t.bytes.assign(bytes(e), bytes(e) + e.size);
  return t;
}

void SafetensorsReader::drop_pages(const Entry& e) const { drop_pages(e, 0, e.size); }

void SafetensorsReader::drop_pages(const Entry& e, uint64_t begin_byte, uint64_t end_byte) const {
  // Whole pages inside the range only: bytes outside it on a shared page stay mapped.
  end_byte = std::min(end_byte, e.size);
  if (begin_byte >= end_byte) return;
  const uintptr_t page = static_cast<uintptr_t>(::sysconf(_SC_PAGESIZE));
  const uintptr_t begin = reinterpret_cast<uintptr_t>(bytes(e)) + begin_byte;
  const uintptr_t first = (begin + page - 1) / page * page, last = (begin + (end_byte - begin_byte)) / page * page;
  if (last > first) ::madvise(reinterpret_cast<void*>(first), last - first, MADV_DONTNEED);
}

// ---- writing -----------------------------------------------------------------------------------------------

std::vector<uint8_t> serialize_safetensors(const SafetensorsFile& file) {
  const std::string header = header_text(file);
  std::string prefix;
  append_u64_le(prefix, header.size());
  std::vector<uint8_t> out(prefix.begin(), prefix.end());
  out.insert(out.end(), header.begin(), header.end());
  for (const auto& [name, t] : file.tensors) out.insert(out.end(), t.bytes.begin(), t.bytes.end());
  return out;
}

void write_safetensors(const std::string& path, const SafetensorsFile& file) {
  std::string prefix;
  const std::string header = header_text(file);  // validates before anything touches the disk
  append_u64_le(prefix, header.size());
  const std::string tmp = path + ".tmp";
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw SafetensorsError("safetensors " + path + ": cannot create " + tmp + ": " + std::strerror(errno));
  bool ok = std::fwrite(prefix.data(), 1, prefix.size(), f) == prefix.size() &&
            std::fwrite(header.data(), 1, header.size(), f) == header.size();
  for (const auto& [name, t] : file.tensors) {
    if (!ok) break;
    ok = t.bytes.empty() || std::fwrite(t.bytes.data(), 1, t.bytes.size(), f) == t.bytes.size();
  }
  ok = (std::fflush(f) == 0) && ok;
  const int saved_errno = errno;
  ok = (std::fclose(f) == 0) && ok;
  if (!ok) {
    std::remove(tmp.c_str());
    throw SafetensorsError("safetensors " + path + ": write failed: " + std::strerror(saved_errno));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    std::remove(tmp.c_str());
    throw SafetensorsError("safetensors " + path + ": cannot rename " + tmp + ": " + std::strerror(e));
  }
}

}  // namespace omniloc
