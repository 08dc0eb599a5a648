// safetensors read and write: 8-byte little-endian header length, a JSON header, then the raw tensor bytes.
// https://github.com/huggingface/safetensors (format description). The reader enforces the format's rules:
// header at most 100,000,000 bytes and starting with '{', known dtypes, offsets in bounds and consistent with
// shape x dtype, the tensors covering the data area with no gaps or overlaps, overflow-checked arithmetic.
// Every error is a SafetensorsError whose message names the file and the problem.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/tensor.h"

namespace omniloc {

enum class DType { F32, F16, BF16, F64, I64, I32, I16, I8, U8, BOOL };
const char* dtype_name(DType d);      // safetensors spelling: "F32", "BF16", ...
size_t dtype_size(DType d);

// A tensor as stored: any dtype, raw little-endian bytes.
struct RawTensor {
  DType dtype = DType::F32;
  Shape shape;
  std::vector<uint8_t> bytes;

  // float32 copy of the values (F32, F16, BF16, F64, integer types converted); throws for BOOL.
  Tensor to_float_tensor() const;
  static RawTensor from_tensor(const Tensor& t);  // F32
  // F32, F16, BF16 or F64 (rounded to nearest even); throws SafetensorsError for other dtypes.
  static RawTensor from_tensor(const Tensor& t, DType dtype);
  int64_t numel() const;
};

struct SafetensorsFile {
  std::map<std::string, std::string> metadata;      // "__metadata__", string -> string
  std::vector<std::pair<std::string, RawTensor>> tensors;  // in data order
  const RawTensor* find(const std::string& name) const;
};

class SafetensorsError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The dtype spelled as in safetensors ("F32", ...); throws SafetensorsError for an unknown spelling.
DType dtype_from_name(const std::string& name);

// IEEE binary16 and bfloat16 conversions (round to nearest even; NaN stays NaN, overflow becomes infinity).
float half_to_float(uint16_t h);
uint16_t float_to_half(float f);
float bfloat16_to_float(uint16_t b);
uint16_t float_to_bfloat16(float f);

// Byte size of `shape` x dtype, or throws SafetensorsError (`what` names the tensor) on a negative dimension
// or when the product does not fit in int64.
uint64_t checked_byte_size(const Shape& shape, DType dtype, const std::string& what);

// The file is memory-mapped while parsing, so a large file is held in memory once (as the RawTensors).
SafetensorsFile read_safetensors(const std::string& path);
SafetensorsFile parse_safetensors(const uint8_t* data, size_t size, const std::string& name_for_errors);
// The same file read tensor by tensor: the file stays memory-mapped (validated exactly as read_safetensors
// validates it) and a tensor's bytes are read straight from the mapping, so loading a large model never
// holds a second copy of it. drop_pages() gives a tensor's pages back once it has been copied out (they are
// read from the file again if touched). Bytes are valid while the reader lives.
class SafetensorsReader {
 public:
  struct Entry {
    std::string name;
    DType dtype = DType::F32;
    Shape shape;
    uint64_t offset = 0, size = 0;  // in the data area
  };
  explicit SafetensorsReader(const std::string& path);
  ~SafetensorsReader();
  SafetensorsReader(const SafetensorsReader&) = delete;
  SafetensorsReader& operator=(const SafetensorsReader&) = delete;

  const std::string& path() const { return path_; }
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  const std::vector<Entry>& entries() const { return entries_; }  // in data order
  const uint8_t* bytes(const Entry& e) const;
  RawTensor read(const Entry& e) const;  // a copy of one tensor
  void drop_pages(const Entry& e) const;
  void drop_pages(const Entry& e, uint64_t begin, uint64_t end) const;  // bytes [begin, end) of the tensor

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_;
  std::map<std::string, std::string> metadata_;
  std::vector<Entry> entries_;
};

// Writes to path + ".tmp" then renames, so a crash never leaves a half-written file under `path`.
void write_safetensors(const std::string& path, const SafetensorsFile& file);
std::vector<uint8_t> serialize_safetensors(const SafetensorsFile& file);

}  // namespace omniloc
