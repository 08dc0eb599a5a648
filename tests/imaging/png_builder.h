// A minimal PNG writer for tests (stored, uncompressed deflate), so tests can craft files stb_image_write
// cannot make: 16-bit samples, grey+alpha, forged headers.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace omniloc::test {

struct PngSpec {
  uint32_t width = 1, height = 1;
  uint8_t bit_depth = 8;   // 8 or 16
  uint8_t color_type = 2;  // 0 grey, 2 RGB, 4 grey+alpha, 6 RGBA
  std::vector<uint8_t> samples;  // big-endian when 16-bit, row-major, no filter bytes
};

inline uint32_t png_crc32(const uint8_t* data, size_t n, uint32_t crc = 0xffffffffu) {
  for (size_t i = 0; i < n; ++i) {
    crc ^= data[i];
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  return crc;
}

inline std::vector<uint8_t> build_png(const PngSpec& spec) {
  std::vector<uint8_t> out = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  auto put32 = [](std::vector<uint8_t>& v, uint32_t x) {
    for (int s = 24; s >= 0; s -= 8) v.push_back(static_cast<uint8_t>(x >> s));
  };
  auto chunk = [&](const char* type, const std::vector<uint8_t>& body) {
    put32(out, static_cast<uint32_t>(body.size()));
    std::vector<uint8_t> typed(type, type + 4);
    typed.insert(typed.end(), body.begin(), body.end());
    out.insert(out.end(), typed.begin(), typed.end());
    put32(out, png_crc32(typed.data(), typed.size()) ^ 0xffffffffu);
  };
  std::vector<uint8_t> ihdr;
  put32(ihdr, spec.width);
  put32(ihdr, spec.height);
  ihdr.insert(ihdr.end(), {spec.bit_depth, spec.color_type, 0, 0, 0});
  chunk("IHDR", ihdr);
  // Raw scanlines with filter byte 0.
  const int per_pixel = (spec.color_type == 0 ? 1 : spec.color_type == 2 ? 3 : spec.color_type == 4 ? 2 : 4) *
                        (spec.bit_depth / 8);
  const size_t row = static_cast<size_t>(spec.width) * per_pixel;
  std::vector<uint8_t> raw;
  for (uint32_t y = 0; y < spec.height; ++y) {
    raw.push_back(0);
    const size_t begin = y * row;
    for (size_t i = 0; i < row; ++i) raw.push_back(begin + i < spec.samples.size() ? spec.samples[begin + i] : 0);
  }
  std::vector<uint8_t> z = {0x78, 0x01};
  size_t pos = 0;
  do {
    const size_t n = std::min<size_t>(65535, raw.size() - pos);
    const bool last = pos + n == raw.size();
    z.push_back(last ? 1 : 0);
    z.push_back(static_cast<uint8_t>(n));
    z.push_back(static_cast<uint8_t>(n >> 8));
    z.push_back(static_cast<uint8_t>(~n));
    z.push_back(static_cast<uint8_t>(~n >> 8));
    z.insert(z.end(), raw.begin() + pos, raw.begin() + pos + n);
    pos += n;
  } while (pos < raw.size());
  uint32_t a = 1, b = 0;
  for (uint8_t v : raw) {
    a = (a + v) % 65521;
    b = (b + a) % 65521;
  }
  put32(z, (b << 16) | a);
  chunk("IDAT", z);
  chunk("IEND", {});
  return out;
}

}  // namespace omniloc::test
