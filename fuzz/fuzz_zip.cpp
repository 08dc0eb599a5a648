// libFuzzer target: the zip reader and the whole checkpoint sniffing path (zip, legacy, safetensors) on
// arbitrary bytes: success or a CheckpointError / SafetensorsError, nothing else.
#include <cstddef>
#include <cstdint>

#include "engine/safetensors.h"
#include "weights_converter/checkpoint.h"
#include "weights_converter/errors.h"
#include "weights_converter/zip_reader.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace omniloc::convert;
  try {
    ZipArchive zip(data, size, "fuzz");
    for (const auto& e : zip.entries()) (void)zip.read(e);
  } catch (const CheckpointError&) {
  }
  try {
    (void)parse_checkpoint(data, size, "fuzz");
  } catch (const CheckpointError&) {
  } catch (const omniloc::SafetensorsError&) {
  }
  return 0;
}
