// libFuzzer target: parse_safetensors on arbitrary bytes must either succeed or throw SafetensorsError.
#include <cstddef>
#include <cstdint>

#include "engine/safetensors.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    omniloc::SafetensorsFile f = omniloc::parse_safetensors(data, size, "fuzz");
    for (const auto& [name, t] : f.tensors)
      if (t.dtype != omniloc::DType::BOOL && t.bytes.size() < (1u << 20)) (void)t.to_float_tensor();
    (void)omniloc::serialize_safetensors(f);
  } catch (const omniloc::SafetensorsError&) {
  }
  return 0;
}
