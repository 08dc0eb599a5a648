// NumPy .npy files of float32, C order, little-endian (format versions 1.0, 2.0 and 3.0 read; 1.0 written
// unless the header needs 2.0). https://numpy.org/doc/stable/reference/generated/numpy.lib.format.html
//
//   write_npy("logits.npy", logits);          // any shape, batch first as the tensor is
//   Tensor x = read_npy("input.npy");         // throws NpyError naming the file on anything else
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/tensor.h"

namespace omniloc {

class NpyError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

Tensor read_npy(const std::string& path);
// Parses an in-memory .npy (fuzzing, tests); errors name `name_for_errors`.
Tensor parse_npy(const uint8_t* data, size_t size, const std::string& name_for_errors);
// Writes atomically (path + ".tmp", then rename).
void write_npy(const std::string& path, const Tensor& t);
std::vector<uint8_t> serialize_npy(const Tensor& t);

}  // namespace omniloc
