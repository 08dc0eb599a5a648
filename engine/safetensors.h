// safetensors read and write: 8-byte little-endian header length, a JSON header, then the raw tensor bytes.
// https://github.com/huggingface/safetensors (format description). The reader enforces the format's rules:
// header at most 100,000,000 bytes and starting with '{', known dtypes, offsets in bounds and consistent with
// shape x dtype, the tensors covering the data area with no gaps or overlaps, overflow-checked arithmetic.
// Every error is a SafetensorsError whose message names the file and the problem.
#pragma once

#include <cstdint>
#include <map>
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

SafetensorsFile read_safetensors(const std::string& path);
SafetensorsFile parse_safetensors(const uint8_t* data, size_t size, const std::string& name_for_errors);
// Writes to path + ".tmp" then renames, so a crash never leaves a half-written file under `path`.
void write_safetensors(const std::string& path, const SafetensorsFile& file);
std::vector<uint8_t> serialize_safetensors(const SafetensorsFile& file);

}  // namespace omniloc
