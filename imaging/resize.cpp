// Bilinear resize (PyTorch align_corners=False convention) and crop.
#include "imaging/resize.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>

namespace omniloc {

namespace {

// For each output coordinate: the two input taps and the weight of the second one.
struct Taps {
  std::vector<int> lo, hi;
  std::vector<float> frac;
};

void fill_bilinear_taps(int in_size, int out_size, Taps& t) {
  t.lo.resize(out_size);
  t.hi.resize(out_size);
  t.frac.resize(out_size);
  const float scale = static_cast<float>(in_size) / static_cast<float>(out_size);
  for (int o = 0; o < out_size; ++o) {
    float src = (static_cast<float>(o) + 0.5f) * scale - 0.5f;
    if (src < 0.0f) src = 0.0f;  // PyTorch clamps the left edge; the right edge is handled by hi below
    int lo = static_cast<int>(src);
    if (lo > in_size - 1) lo = in_size - 1;
    t.lo[o] = lo;
    t.hi[o] = std::min(lo + 1, in_size - 1);
    t.frac[o] = src - static_cast<float>(lo);
  }
}

Taps bilinear_taps(int in_size, int out_size) {
  Taps t;
  fill_bilinear_taps(in_size, out_size, t);
  return t;
}

void check_sizes(const Image& image, int width, int height) {
  if (width <= 0 || height <= 0)
    throw std::invalid_argument("resize_bilinear: target size " + std::to_string(width) + "x" +
                                std::to_string(height) + " must be positive");
  if (image.width <= 0 || image.height <= 0)
    throw std::invalid_argument("resize_bilinear: empty source image");
}

// out (already width x height x channels) from image through the taps.
void resample(const Image& image, const Taps& tx, const Taps& ty, Image& out) {
  const int c = image.channels;
  for (int y = 0; y < out.height; ++y) {
    const uint8_t* r0 = image.at(0, ty.lo[y]);
    const uint8_t* r1 = image.at(0, ty.hi[y]);
    const float fy = ty.frac[y];
    uint8_t* dst = out.at(0, y);
    for (int x = 0; x < out.width; ++x) {
      const int a = tx.lo[x] * c, b = tx.hi[x] * c;
      const float fx = tx.frac[x];
      for (int k = 0; k < c; ++k) {
        // Same order as PyTorch's separable form: along x in each row, then along y.
        const float top = (1.0f - fx) * r0[a + k] + fx * r0[b + k];
        const float bottom = (1.0f - fx) * r1[a + k] + fx * r1[b + k];
        const float v = (1.0f - fy) * top + fy * bottom;
        dst[x * c + k] = static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L));
      }
    }
  }
}

}  // namespace

Image resize_bilinear(const Image& image, int width, int height) {
  check_sizes(image, width, height);
  if (width == image.width && height == image.height) return image;
  Image out = Image::blank(width, height, image.channels);
  resample(image, bilinear_taps(image.width, width), bilinear_taps(image.height, height), out);
  return out;
}

void resize_bilinear_into(const Image& image, int width, int height, Image& out) {
  check_sizes(image, width, height);
  if (&out == &image) throw std::invalid_argument("resize_bilinear_into: out aliases the source image");
  out.width = width;
  out.height = height;
  out.channels = image.channels;
  out.pixels.resize(static_cast<size_t>(width) * height * image.channels);  // keeps its capacity
  if (width == image.width && height == image.height) {
    std::copy(image.pixels.begin(), image.pixels.end(), out.pixels.begin());
    return;
  }
  thread_local Taps tx, ty;
  fill_bilinear_taps(image.width, width, tx);
  fill_bilinear_taps(image.height, height, ty);
  resample(image, tx, ty, out);
}

Image crop(const Image& image, int x, int y, int width, int height) {
  if (width <= 0 || height <= 0 || x < 0 || y < 0 || x > image.width - width || y > image.height - height)
    throw std::invalid_argument("crop: window " + std::to_string(width) + "x" + std::to_string(height) + " at (" +
                                std::to_string(x) + "," + std::to_string(y) + ") does not fit in a " +
                                std::to_string(image.width) + "x" + std::to_string(image.height) + " image");
  Image out = Image::blank(width, height, image.channels);
  const size_t row = static_cast<size_t>(width) * image.channels;
  for (int r = 0; r < height; ++r) std::memcpy(out.at(0, r), image.at(x, y + r), row);
  return out;
}

}  // namespace omniloc
