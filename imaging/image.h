// 8-bit RGB images and their conversion to network input.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/tensor.h"

namespace omniloc {

// Interleaved 8-bit pixels, row-major, `channels` per pixel (3 = RGB).
struct Image {
  int width = 0, height = 0, channels = 3;
  std::vector<uint8_t> pixels;  // height * width * channels

  uint8_t* at(int x, int y) { return &pixels[(static_cast<size_t>(y) * width + x) * channels]; }
  const uint8_t* at(int x, int y) const { return &pixels[(static_cast<size_t>(y) * width + x) * channels]; }
  static Image blank(int width, int height, int channels = 3, uint8_t value = 0);
};

class ImageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Decoding is hardened: stbi_info first, dimensions capped (default 16384 per side, 64 Mpixel), 8-bit only,
// JPEG and PNG only. Errors (ImageError) name the file and the problem.
// Every decoded image is 3-channel RGB: grey is replicated, grey+alpha and RGBA drop the alpha (no
// compositing: the datasets are opaque photos). A 16-bit PNG is converted to 8 bits by keeping the high byte
// (v >> 8, what stb does), never silently misread.
struct DecodeLimits {
  int max_side = 16384;                    // per dimension; also stb's compiled-in ceiling
  int64_t max_pixels = int64_t{64} << 20;  // 64 Mpixel (192 MB as RGB)
  size_t max_file_bytes = size_t{256} << 20;
};
Image read_image(const std::string& path);
Image read_image(const std::string& path, const DecodeLimits& limits);
Image decode_image(const uint8_t* data, size_t size, const std::string& name_for_errors);
Image decode_image(const uint8_t* data, size_t size, const std::string& name_for_errors, const DecodeLimits& limits);
void write_png(const std::string& path, const Image& image);
void write_jpeg(const std::string& path, const Image& image, int quality = 95);
// Writes by extension (.png / .jpg / .jpeg, case-insensitive); anything else is an ImageError.
// Writers accept 1, 3 or 4 channels; JPEG quality is clamped to 1..100.
void write_image(const std::string& path, const Image& image);
// Encodes to memory (for tests and tools that do not want a file).
std::vector<uint8_t> encode_png(const Image& image);
std::vector<uint8_t> encode_jpeg(const Image& image, int quality = 95);

enum class Normalization { None, ImageNet };
// [3, H, W] float tensor: RGB / 255, then optionally ImageNet mean/std, computed in float32 in the order
// torchvision's ToTensor + Normalize uses ((v / 255 - mean) / std), so the values match it bit for bit.
// The image must have 3 channels.
Tensor image_to_tensor(const Image& image, Normalization norm = Normalization::None);
// Writes into an existing [3, H, W] slot (a batch row), without allocating.
void image_to_tensor_into(const Image& image, Normalization norm, float* out);

}  // namespace omniloc
