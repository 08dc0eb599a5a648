// Image decode/encode (stb, hardened) and conversion to network input tensors.
#include "imaging/image.h"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>

#include "imaging/stb_config.h"

namespace omniloc {

namespace {

[[noreturn]] void fail(const std::string& name, const std::string& problem) {
  throw ImageError("image '" + name + "': " + problem);
}

void check_writable_image(const Image& image, const std::string& path) {
  if (image.width <= 0 || image.height <= 0)
    fail(path, "cannot write an empty image (" + std::to_string(image.width) + "x" + std::to_string(image.height) + ")");
  if (image.channels != 1 && image.channels != 3 && image.channels != 4)
    fail(path, "cannot write " + std::to_string(image.channels) + " channels (1, 3 or 4 supported)");
  if (image.pixels.size() != static_cast<size_t>(image.width) * image.height * image.channels)
    fail(path, "pixel buffer holds " + std::to_string(image.pixels.size()) + " bytes, expected " +
                   std::to_string(static_cast<size_t>(image.width) * image.height * image.channels));
  if (image.width > 16384 || image.height > 16384) fail(path, "too large to encode (max 16384 per side)");
}

void append_bytes(void* context, void* data, int size) {
  auto* out = static_cast<std::vector<uint8_t>*>(context);
  const auto* bytes = static_cast<const uint8_t*>(data);
  out->insert(out->end(), bytes, bytes + size);
}

void write_bytes(const std::string& path, const std::vector<uint8_t>& bytes) {
  std::unique_ptr<FILE, int (*)(FILE*)> f(std::fopen(path.c_str(), "wb"), std::fclose);
  if (!f) fail(path, std::string("cannot open for writing: ") + std::strerror(errno));
  if (std::fwrite(bytes.data(), 1, bytes.size(), f.get()) != bytes.size())
    fail(path, std::string("write failed: ") + std::strerror(errno));
  if (std::fclose(f.release()) != 0) fail(path, std::string("close failed: ") + std::strerror(errno));
}

std::string lower_extension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

// stb grows its IDAT buffer to whatever length a chunk header declares before reading it, so a 100-byte file
// can make it allocate 2 GB (found by fuzz/fuzz_image.cpp). Walk the chunk headers first: every chunk up to
// IEND must fit inside the bytes we actually hold.
void check_png_chunks(const uint8_t* data, size_t size, const std::string& name) {
  size_t pos = 8;  // after the signature
  while (pos + 8 <= size) {
    const uint32_t length = (uint32_t{data[pos]} << 24) | (uint32_t{data[pos + 1]} << 16) |
                            (uint32_t{data[pos + 2]} << 8) | uint32_t{data[pos + 3]};
    const bool is_end = std::memcmp(data + pos + 4, "IEND", 4) == 0;
    if (length > size - pos - 8 || size - pos - 8 - length < 4)
      fail(name, "corrupt or truncated PNG: chunk at byte " + std::to_string(pos) + " declares " +
                     std::to_string(length) + " bytes but the file holds " + std::to_string(size - pos) +
                     " from there");
    pos += 12 + static_cast<size_t>(length);
    if (is_end) return;
  }
  fail(name, "truncated PNG (no IEND chunk)");
}

// stb 2.27 builds a JPEG Huffman table before checking that its 16 code counts sum to at most 256, writing
// past a 257-byte array (found by fuzz/fuzz_image.cpp under UBSan, then a segfault). An earlier version walked
// the markers the way stb reads them, but stb resyncs after a scan in ways such a walk can miss (the fuzzer
// found a file starting FF FF D8, which stb takes for a JPEG and the walk did not, and stb's end-of-scan
// skip takes the byte after ANY 0xFF as a marker). So this check does not model stb's position at all:
// stb only ever parses a DHT after reading the marker byte 0xC4, and in every path that yields a marker
// (stbi__get_marker, the entropy decoder's stbi__grow_buffer_unsafe, the end-of-scan skip in
// stbi__decode_jpeg_image) that byte immediately follows a 0xFF byte in the file. Running stb's own table loop
// from EVERY FF C4 pair (reading zeros past the end, as stbi__get8 does) therefore sees every table stb could
// build, whatever path led there: a provable superset. The price is a false reject when FF C4 occurs by
// chance inside other data (APPn/EXIF/ICC metadata, a DQT) AND the bytes after it look like a table header
// with more than 256 codes; entropy-coded data cannot hold FF C4 (an FF there is always stuffed as FF 00).
// See docs/augmentation.md for the measured rate on real files (none rejected).
class JpegHuffmanGuard {
 public:
  JpegHuffmanGuard(const uint8_t* data, size_t size, const std::string& name)
      : data_(data), size_(size), name_(name) {}

  void check_all() {
    for (size_t i = 0; i + 1 < size_; ++i)
      if (data_[i] == 0xff && data_[i + 1] == 0xc4) check_segment_after(i + 2);
  }

 private:
  uint8_t byte(size_t p) const { return p < size_ ? data_[p] : 0; }  // stbi__get8 gives 0 past the end

  // stb's DHT loop (stbi__process_marker, case 0xC4) from the length field at `p`.
  void check_segment_after(size_t p) {
    long remaining = ((long{byte(p)} << 8) | byte(p + 1)) - 2;
    p += 2;
    while (remaining > 0) {
      const uint8_t q = byte(p);
      if ((q >> 4) > 1 || (q & 15) > 3) return;  // stb refuses the header before building anything
      // Overlapping FF C4 pairs in crafted data could make the walks quadratic in the file size (each up to
      // 3855 tables); a real file needs a few dozen table reads, so past a generous budget the file is refused.
      if (--budget_ < 0)
        fail(name_, "corrupt JPEG: too many overlapping Huffman table markers to check (over " +
                        std::to_string(budget_limit()) + " tables)");
      size_t codes = 0;
      for (size_t i = 1; i <= 16; ++i) codes += byte(p + i);
      if (codes > 256)
        fail(name_, "corrupt JPEG: Huffman table at byte " + std::to_string(p) + " declares " +
                        std::to_string(codes) + " codes (at most 256)");
      p += 17 + codes;
      remaining -= static_cast<long>(17 + codes);
      if (p >= size_) return;  // only zeros from here on: tables of 0 codes, never over 256
    }
  }

  long budget_limit() const { return static_cast<long>(size_ / 4) + (1L << 16); }

  const uint8_t* data_;
  size_t size_;
  const std::string& name_;
  long budget_ = budget_limit();
};

// stb decodes a buffer as JPEG only if its first byte is 0xFF (stbi__jpeg_test: fill bytes, then SOI); PNG is
// tried before JPEG when loading and starts 0x89, so the two checks never both apply.
bool stb_may_read_as_jpeg(const uint8_t* data, size_t size) { return size >= 1 && data[0] == 0xff; }

}  // namespace

Image Image::blank(int width, int height, int channels, uint8_t value) {
  if (width < 0 || height < 0 || channels <= 0)
    throw std::invalid_argument("Image::blank: bad size " + std::to_string(width) + "x" + std::to_string(height) +
                                "x" + std::to_string(channels));
  Image image;
  image.width = width;
  image.height = height;
  image.channels = channels;
  image.pixels.assign(static_cast<size_t>(width) * height * channels, value);
  return image;
}

Image decode_image(const uint8_t* data, size_t size, const std::string& name) {
  return decode_image(data, size, name, DecodeLimits{});
}

Image decode_image(const uint8_t* data, size_t size, const std::string& name, const DecodeLimits& limits) {
  if (size == 0 || data == nullptr) fail(name, "empty file");
  if (size > limits.max_file_bytes)
    fail(name, "file of " + std::to_string(size) + " bytes exceeds the cap of " + std::to_string(limits.max_file_bytes));
  if (size > static_cast<size_t>(INT32_MAX)) fail(name, "file too large for the decoder");
  const int len = static_cast<int>(size);
  int w = 0, h = 0, comp = 0;
  // Before stb sees any byte: stbi_info already parses JPEG tables up to the frame header.
  static constexpr uint8_t kPngSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (size >= 8 && std::memcmp(data, kPngSignature, 8) == 0) check_png_chunks(data, size, name);
  if (stb_may_read_as_jpeg(data, size)) JpegHuffmanGuard(data, size, name).check_all();
  // Only the header is read here, so a bomb is refused before any pixel memory is allocated.
  if (!stbi_info_from_memory(data, len, &w, &h, &comp)) {
    const char* reason = stbi_failure_reason();
    fail(name, std::string("not a readable JPEG or PNG (") + (reason ? reason : "unknown format") + ")");
  }
  if (w <= 0 || h <= 0) fail(name, "zero-sized image " + std::to_string(w) + "x" + std::to_string(h));
  if (w > limits.max_side || h > limits.max_side)
    fail(name, "dimensions " + std::to_string(w) + "x" + std::to_string(h) + " exceed the cap of " +
                   std::to_string(limits.max_side) + " per side");
  if (static_cast<int64_t>(w) * h > limits.max_pixels)
    fail(name, "dimensions " + std::to_string(w) + "x" + std::to_string(h) + " exceed the cap of " +
                   std::to_string(limits.max_pixels) + " pixels");
  if (comp < 1 || comp > 4) fail(name, "unsupported channel count " + std::to_string(comp));
  // stbi_load_* converts 16-bit PNG samples to 8 bits (high byte) and grey/RGBA to the 3 channels we ask for.
  int dw = 0, dh = 0, dcomp = 0;
  std::unique_ptr<stbi_uc, void (*)(void*)> pixels(stbi_load_from_memory(data, len, &dw, &dh, &dcomp, 3),
                                                   stbi_image_free);
  if (!pixels) {
    const char* reason = stbi_failure_reason();
    fail(name, std::string("corrupt or truncated (") + (reason ? reason : "decoder failed") + ")");
  }
  if (dw != w || dh != h) fail(name, "decoded size differs from the header");
  Image image;
  image.width = w;
  image.height = h;
  image.channels = 3;
  image.pixels.assign(pixels.get(), pixels.get() + static_cast<size_t>(w) * h * 3);
  return image;
}

Image read_image(const std::string& path) { return read_image(path, DecodeLimits{}); }

Image read_image(const std::string& path, const DecodeLimits& limits) {
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(status)) fail(path, "no such file");
  if (!std::filesystem::is_regular_file(status)) fail(path, "not a regular file");
  const auto file_size = std::filesystem::file_size(path, ec);
  if (ec) fail(path, "cannot read the size: " + ec.message());
  if (file_size == 0) fail(path, "empty file");
  if (file_size > limits.max_file_bytes)
    fail(path, "file of " + std::to_string(file_size) + " bytes exceeds the cap of " +
                   std::to_string(limits.max_file_bytes));
  std::unique_ptr<FILE, int (*)(FILE*)> f(std::fopen(path.c_str(), "rb"), std::fclose);
  if (!f) fail(path, std::string("cannot open: ") + std::strerror(errno));
  std::vector<uint8_t> bytes(static_cast<size_t>(file_size));
  const size_t got = std::fread(bytes.data(), 1, bytes.size(), f.get());
  if (got != bytes.size()) fail(path, "short read (" + std::to_string(got) + " of " + std::to_string(bytes.size()) + " bytes)");
  return decode_image(bytes.data(), bytes.size(), path, limits);
}

std::vector<uint8_t> encode_png(const Image& image) {
  check_writable_image(image, "<png>");
  std::vector<uint8_t> out;
  if (!stbi_write_png_to_func(append_bytes, &out, image.width, image.height, image.channels, image.pixels.data(),
                              image.width * image.channels))
    fail("<png>", "PNG encoding failed");
  return out;
}

std::vector<uint8_t> encode_jpeg(const Image& image, int quality) {
  check_writable_image(image, "<jpeg>");
  if (image.channels == 4) {
    // JPEG has no alpha: stb would drop it anyway, say so by converting explicitly.
    Image rgb = Image::blank(image.width, image.height, 3);
    for (size_t i = 0, n = static_cast<size_t>(image.width) * image.height; i < n; ++i)
      std::memcpy(&rgb.pixels[i * 3], &image.pixels[i * 4], 3);
    return encode_jpeg(rgb, quality);
  }
  std::vector<uint8_t> out;
  if (!stbi_write_jpg_to_func(append_bytes, &out, image.width, image.height, image.channels, image.pixels.data(),
                              std::clamp(quality, 1, 100)))
    fail("<jpeg>", "JPEG encoding failed");
  return out;
}

void write_png(const std::string& path, const Image& image) {
  check_writable_image(image, path);
  write_bytes(path, encode_png(image));
}

void write_jpeg(const std::string& path, const Image& image, int quality) {
  check_writable_image(image, path);
  write_bytes(path, encode_jpeg(image, quality));
}

void write_image(const std::string& path, const Image& image) {
  const std::string ext = lower_extension(path);
  if (ext == ".png") return write_png(path, image);
  if (ext == ".jpg" || ext == ".jpeg") return write_jpeg(path, image);
  fail(path, "unknown image extension '" + ext + "' (use .png, .jpg or .jpeg)");
}

namespace {
constexpr float kImageNetMean[3] = {0.485f, 0.456f, 0.406f};
constexpr float kImageNetStd[3] = {0.229f, 0.224f, 0.225f};
}  // namespace

void image_to_tensor_into(const Image& image, Normalization norm, float* out) {
  if (image.channels != 3)
    throw ImageError("image_to_tensor: expected 3 channels, got " + std::to_string(image.channels));
  if (image.pixels.size() != static_cast<size_t>(image.width) * image.height * 3)
    throw ImageError("image_to_tensor: pixel buffer size does not match " + std::to_string(image.width) + "x" +
                     std::to_string(image.height));
  const size_t plane = static_cast<size_t>(image.width) * image.height;
  const uint8_t* px = image.pixels.data();
  for (int c = 0; c < 3; ++c) {
    float* dst = out + c * plane;
    if (norm == Normalization::ImageNet) {
      const float mean = kImageNetMean[c], stddev = kImageNetStd[c];
      for (size_t i = 0; i < plane; ++i) dst[i] = (static_cast<float>(px[i * 3 + c]) / 255.0f - mean) / stddev;
    } else {
      for (size_t i = 0; i < plane; ++i) dst[i] = static_cast<float>(px[i * 3 + c]) / 255.0f;
    }
  }
}

Tensor image_to_tensor(const Image& image, Normalization norm) {
  Tensor t = Tensor::empty({3, image.height, image.width});
  image_to_tensor_into(image, norm, t.data());
  return t;
}

}  // namespace omniloc
