// The converter's one error type: a malformed or unsupported checkpoint. Messages name the file and what is wrong.
#pragma once

#include <stdexcept>
#include <string>

namespace omniloc::convert {

class CheckpointError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace omniloc::convert
