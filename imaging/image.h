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
Image read_image(const std::string& path);
Image decode_image(const uint8_t* data, size_t size, const std::string& name_for_errors);
void write_png(const std::string& path, const Image& image);
void write_jpeg(const std::string& path, const Image& image, int quality = 95);
// Writes by extension (.png / .jpg / .jpeg).
void write_image(const std::string& path, const Image& image);

enum class Normalization { None, ImageNet };
// [3, H, W] float tensor: RGB / 255, then optionally ImageNet mean/std.
Tensor image_to_tensor(const Image& image, Normalization norm = Normalization::None);
// Writes into an existing [3, H, W] slot (a batch row), without allocating.
void image_to_tensor_into(const Image& image, Normalization norm, float* out);

}  // namespace omniloc
