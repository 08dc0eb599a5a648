// libFuzzer target for the image decoder: any bytes must give an Image or an ImageError, never a crash, a leak
// or undefined behaviour (build with -DOMNILOC_FUZZ=ON and clang; seeds in fuzz/corpus/image/).
#include <cstddef>
#include <cstdint>

#include "imaging/image.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // Smaller caps than the defaults keep each run fast; the checks exercised are the same.
  const omniloc::DecodeLimits limits{.max_side = 4096, .max_pixels = int64_t{4} << 20, .max_file_bytes = 1 << 20};
  try {
    const omniloc::Image image = omniloc::decode_image(data, size, "fuzz", limits);
    // Touch every pixel so a short buffer would be caught by ASan.
    unsigned sum = 0;
    for (uint8_t v : image.pixels) sum += v;
    if (image.pixels.size() != static_cast<size_t>(image.width) * image.height * 3) __builtin_trap();
    (void)sum;
  } catch (const omniloc::ImageError&) {
  }
  return 0;
}
