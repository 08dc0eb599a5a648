// Decode/encode round trips, channel conversion and the hardening of decode_image against bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "common/test_util.h"
#include "imaging/image.h"
#include "png_builder.h"

namespace omniloc {
namespace {

Image gradient_image(int w, int h) {
  Image im = Image::blank(w, h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      uint8_t* p = im.at(x, y);
      p[0] = static_cast<uint8_t>(x * 255 / std::max(1, w - 1));
      p[1] = static_cast<uint8_t>(y * 255 / std::max(1, h - 1));
      p[2] = static_cast<uint8_t>((x + y) * 7 % 256);
    }
  return im;
}

// Expects an ImageError whose message contains every fragment.
void expect_image_error(const std::function<void()>& f, const std::vector<std::string>& fragments) {
  try {
    f();
    ADD_FAILURE() << "no ImageError thrown";
  } catch (const ImageError& e) {
    for (const auto& s : fragments) EXPECT_NE(std::string(e.what()).find(s), std::string::npos) << e.what();
  }
}

TEST(ImageIo, PngRoundTripIsExact) {
  const std::string dir = test::temp_dir();
  const Image im = gradient_image(37, 11);
  write_png(dir + "/a.png", im);
  const Image back = read_image(dir + "/a.png");
  EXPECT_EQ(back.width, 37);
  EXPECT_EQ(back.height, 11);
  EXPECT_EQ(back.channels, 3);
  EXPECT_EQ(back.pixels, im.pixels);
  write_image(dir + "/b.PNG", im);
  EXPECT_EQ(read_image(dir + "/b.PNG").pixels, im.pixels);
}

TEST(ImageIo, JpegRoundTripIsClose) {
  // JPEG is lossy: on a smooth gradient at quality 95 the mean error stays well under 2 grey levels
  // (measured ~0.6); a broken encoder or channel swap gives tens.
  const std::string dir = test::temp_dir();
  Image im = Image::blank(64, 32);
  for (int y = 0; y < 32; ++y)
    for (int x = 0; x < 64; ++x) {
      uint8_t* p = im.at(x, y);
      p[0] = static_cast<uint8_t>(x * 4);
      p[1] = static_cast<uint8_t>(y * 8);
      p[2] = static_cast<uint8_t>(128);
    }
  write_image(dir + "/a.jpeg", im);
  const Image back = read_image(dir + "/a.jpeg");
  ASSERT_EQ(back.width, 64);
  ASSERT_EQ(back.height, 32);
  double err = 0;
  for (size_t i = 0; i < im.pixels.size(); ++i) err += std::abs(int(back.pixels[i]) - int(im.pixels[i]));
  EXPECT_LT(err / im.pixels.size(), 2.0);
}

TEST(ImageIo, GreyAndAlphaBecomeRgb) {
  const Image grey = [] {
    Image g = Image::blank(3, 2, 1);
    for (int i = 0; i < 6; ++i) g.pixels[i] = static_cast<uint8_t>(40 * i);
    return g;
  }();
  const Image from_grey = decode_image(encode_png(grey).data(), encode_png(grey).size(), "grey");
  ASSERT_EQ(from_grey.channels, 3);
  for (int i = 0; i < 6; ++i)
    for (int c = 0; c < 3; ++c) EXPECT_EQ(from_grey.pixels[i * 3 + c], 40 * i);
  Image rgba = Image::blank(2, 1, 4);
  rgba.pixels = {10, 20, 30, 0, 40, 50, 60, 255};
  const auto png = encode_png(rgba);
  const Image from_rgba = decode_image(png.data(), png.size(), "rgba");
  EXPECT_EQ(from_rgba.pixels, (std::vector<uint8_t>{10, 20, 30, 40, 50, 60}));  // alpha dropped, not composited
  test::PngSpec ga{.width = 2, .height = 1, .bit_depth = 8, .color_type = 4, .samples = {7, 255, 9, 0}};
  const auto ga_png = test::build_png(ga);
  EXPECT_EQ(decode_image(ga_png.data(), ga_png.size(), "ga").pixels, (std::vector<uint8_t>{7, 7, 7, 9, 9, 9}));
}

TEST(ImageIo, SixteenBitPngKeepsTheHighByte) {
  test::PngSpec spec{.width = 2, .height = 1, .bit_depth = 16, .color_type = 2,
                     .samples = {0x12, 0x34, 0xab, 0xcd, 0xff, 0xff, 0x00, 0x80, 0x7f, 0xff, 0x01, 0x00}};
  const auto png = test::build_png(spec);
  const Image im = decode_image(png.data(), png.size(), "16bit");
  EXPECT_EQ(im.pixels, (std::vector<uint8_t>{0x12, 0xab, 0xff, 0x00, 0x7f, 0x01}));
}

TEST(ImageIo, BadInputGivesImageErrorNamingTheFile) {
  const std::string dir = test::temp_dir();
  const auto png = encode_png(gradient_image(16, 16));
  const auto jpeg = encode_jpeg(gradient_image(16, 16), 90);
  // Empty, missing, directory, text.
  test::write_file_bytes(dir + "/empty.png", {});
  expect_image_error([&] { read_image(dir + "/empty.png"); }, {"empty.png", "empty"});
  expect_image_error([&] { read_image(dir + "/missing.png"); }, {"missing.png", "no such file"});
  expect_image_error([&] { read_image(dir); }, {"not a regular file"});
  const std::string text = "hello, this is not an image at all\n";
  test::write_file_bytes(dir + "/text.jpg", std::vector<uint8_t>(text.begin(), text.end()));
  expect_image_error([&] { read_image(dir + "/text.jpg"); }, {"text.jpg", "not a readable JPEG or PNG"});
  // Truncated at many points: never a crash, always an ImageError (or, for a cut inside trailing chunks, a
  // valid decode of the same size).
  for (const auto* bytes : {&png, &jpeg}) {
    for (size_t cut = 1; cut < bytes->size(); cut += 7) {
      try {
        const Image im = decode_image(bytes->data(), cut, "cut");
        EXPECT_EQ(im.width, 16);
      } catch (const ImageError& e) {
        EXPECT_NE(std::string(e.what()).find("'cut'"), std::string::npos);
      }
    }
  }
  // A forged header: the PNG's IHDR says 20000 x 16 (over the per-side cap) or 10000 x 10000 (100 Mpixel,
  // over the pixel cap); refused from the header, before any allocation.
  auto forge = [&](uint32_t w, uint32_t h) {
    std::vector<uint8_t> f = png;
    for (int i = 0; i < 4; ++i) {
      f[16 + i] = static_cast<uint8_t>(w >> (24 - 8 * i));
      f[20 + i] = static_cast<uint8_t>(h >> (24 - 8 * i));
    }
    return f;
  };
  const auto wide = forge(20000, 16);
  expect_image_error([&] { decode_image(wide.data(), wide.size(), "wide.png"); }, {"wide.png"});
  const auto huge = forge(10000, 10000);
  expect_image_error([&] { decode_image(huge.data(), huge.size(), "huge.png"); }, {"huge.png", "pixels"});
  // Valid header, corrupt body.
  std::vector<uint8_t> corrupt = png;
  for (size_t i = 40; i < corrupt.size() - 12; ++i) corrupt[i] ^= 0x5a;
  expect_image_error([&] { decode_image(corrupt.data(), corrupt.size(), "corrupt.png"); }, {"corrupt.png"});
  // A chunk declaring more bytes than the file holds (stb would first allocate them: 2 GB for this one, the
  // fuzzer's find) is refused from the chunk walk.
  std::vector<uint8_t> forged_idat = png;
  ASSERT_EQ(std::string(forged_idat.begin() + 37, forged_idat.begin() + 41), "IDAT");
  forged_idat[33] = 0x7f, forged_idat[34] = 0xff, forged_idat[35] = 0xff, forged_idat[36] = 0xf0;
  expect_image_error([&] { decode_image(forged_idat.data(), forged_idat.size(), "idat.png"); },
                     {"idat.png", "declares 2147483632 bytes"});
  // A JPEG Huffman table with more than 256 codes (stb 2.27 overruns an array on it: the fuzzer's second find).
  std::vector<uint8_t> bad_dht = jpeg;
  size_t dht = 2;
  while (dht + 1 < bad_dht.size() && !(bad_dht[dht] == 0xff && bad_dht[dht + 1] == 0xc4)) ++dht;
  ASSERT_LT(dht + 21, bad_dht.size());
  bad_dht[dht + 5 + 14] = 200, bad_dht[dht + 5 + 15] = 200;
  expect_image_error([&] { decode_image(bad_dht.data(), bad_dht.size(), "dht.jpeg"); }, {"dht.jpeg", "Huffman"});
  // The file-size cap is checked before reading.
  test::write_file_bytes(dir + "/ok.png", png);
  expect_image_error([&] { read_image(dir + "/ok.png", DecodeLimits{.max_file_bytes = 10}); }, {"exceeds the cap"});
  // Unknown extension on write.
  expect_image_error([&] { write_image(dir + "/x.bmp", gradient_image(2, 2)); }, {"x.bmp", "extension"});
}

TEST(ImageIo, FuzzerFindsStayFixed) {
  // The fuzzer's inputs that crashed or exhausted memory in stb 2.27: each must now be a clean ImageError.
  for (const char* f : {"regress_idat_2gb.png", "regress_dht_overflow.jpeg", "regress_dht_after_junk.jpeg",
                        "regress_dht_cut_short.jpeg"}) {
    const std::string path = std::string(OMNILOC_SOURCE_DIR) + "/fuzz/corpus/image/" + f;
    expect_image_error([&] { read_image(path); }, {f});
  }
  // Starts FF FF D8 (stb skips the fill byte and takes it for a JPEG) and defines a 6000-code table between
  // progressive scans: the marker walk missed it, every-FF-C4 scanning does not.
  const char* open = "open_dht_progressive.jpeg";
  expect_image_error([&] { read_image(std::string(OMNILOC_SOURCE_DIR) + "/fuzz/corpus/image/" + open); },
                     {open, "Huffman table at byte", "codes (at most 256)"});
}

// Index of the first `marker` segment (the 0xFF byte) in an encoded JPEG.
size_t find_marker(const std::vector<uint8_t>& jpeg, uint8_t marker) {
  for (size_t i = 2; i + 1 < jpeg.size(); ++i)
    if (jpeg[i] == 0xff && jpeg[i + 1] == marker) return i;
  return jpeg.size();
}

TEST(ImageIo, EveryHuffmanTableStbCouldReadIsChecked) {
  const auto jpeg = encode_jpeg(gradient_image(16, 16), 90);
  const size_t dht = find_marker(jpeg, 0xc4);
  ASSERT_LT(dht + 21, jpeg.size());
  // Leading fill bytes before SOI: stb still decodes the file as JPEG, so the check must run too.
  std::vector<uint8_t> filled = jpeg;
  filled.insert(filled.begin(), 0xff);
  EXPECT_EQ(decode_image(filled.data(), filled.size(), "filled.jpeg").pixels,
            decode_image(jpeg.data(), jpeg.size(), "plain.jpeg").pixels);
  filled[1 + dht + 5 + 14] = 200, filled[1 + dht + 5 + 15] = 200;
  expect_image_error([&] { decode_image(filled.data(), filled.size(), "filled.jpeg"); }, {"filled.jpeg", "Huffman"});
  // The price of checking every FF C4 pair (documented in docs/augmentation.md): one inside an APP segment is
  // checked like a real DHT. It is refused only if the bytes after it form a table header (class 0-1, id
  // 0-3) with over 256 codes; anything else (here a header byte 0xFF, as in a 16-bit curve near 0xFFC4) decodes.
  auto with_app = [&](uint8_t header_byte) {
    std::vector<uint8_t> app = {0xff, 0xe5, 0x00, 24, 0xff, 0xc4, 0x00, 0x40, header_byte};
    for (int i = 0; i < 16; ++i) app.push_back(100);  // 1600 "codes"
    app.push_back(0);
    std::vector<uint8_t> f = jpeg;
    f.insert(f.begin() + 2, app.begin(), app.end());
    return f;
  };
  const auto benign = with_app(0xff);
  EXPECT_EQ(decode_image(benign.data(), benign.size(), "benign.jpeg").pixels,
            decode_image(jpeg.data(), jpeg.size(), "plain.jpeg").pixels);
  const auto table_like = with_app(0x01);
  expect_image_error([&] { decode_image(table_like.data(), table_like.size(), "app.jpeg"); },
                     {"app.jpeg", "Huffman table at byte 10 declares 1600 codes"});
  // Overlapping FF C4 pairs: a grid of 21-byte "tables" (header 0, counts 0..0 4, values FF C4 FF FF), so every
  // table ends with a pair whose 65533-byte walk runs over the same grid; 2000 of them would need ~6 million
  // table reads (quadratic). The walk is cut at its budget (size / 4 + 65536 tables) with a clear error.
  std::vector<uint8_t> grid;
  for (int i = 0; i < 2000; ++i) {
    grid.insert(grid.end(), 15, 0x00);
    grid.insert(grid.end(), {0x00, 0x04, 0xff, 0xc4, 0xff, 0xff});
  }
  std::vector<uint8_t> dense = jpeg;
  dense.insert(dense.begin() + 2, grid.begin(), grid.end());
  expect_image_error([&] { decode_image(dense.data(), dense.size(), "dense.jpeg"); },
                     {"dense.jpeg", "too many overlapping Huffman table markers"});
}

TEST(ImageIo, UndefinedHuffmanTableDecodesAsMidGrey) {
  // A scan whose components name Huffman tables 2 and 3, which no DHT defined. stb 2.27 mallocs its decoder
  // state, so it would read uninitialised tables (valgrind: 890 errors on this input); stb_config.h makes its
  // allocations zeroed, and an all-zero table decodes every coefficient as 0: exactly mid-grey, every time.
  // A flat image keeps 0xFF bytes out of the entropy data, which stb would otherwise hit as a bad marker.
  auto jpeg = encode_jpeg(Image::blank(16, 16, 3, 200), 90);
  const size_t sos = find_marker(jpeg, 0xda);
  ASSERT_LT(sos + 12, jpeg.size());
  const int components = jpeg[sos + 4];
  ASSERT_EQ(components, 3);
  for (int k = 0; k < components; ++k) jpeg[sos + 6 + 2 * k] = 0x23;  // DC table 2, AC table 3
  const Image im = decode_image(jpeg.data(), jpeg.size(), "undefined_tables.jpeg");
  ASSERT_EQ(im.width, 16);
  for (uint8_t v : im.pixels) ASSERT_EQ(v, 128);
}

TEST(ImageIo, ImageToTensorMatchesToTensorAndNormalize) {
  Image im = Image::blank(2, 1);
  im.pixels = {0, 128, 255, 51, 102, 204};
  const Tensor t = image_to_tensor(im);
  ASSERT_EQ(t.shape(), (Shape{3, 1, 2}));
  EXPECT_EQ(t.to_vector(), (std::vector<float>{0.0f, 51 / 255.0f, 128 / 255.0f, 102 / 255.0f, 1.0f, 204 / 255.0f}));
  const Tensor n = image_to_tensor(im, Normalization::ImageNet);
  // Same float32 operations as torchvision, so exact equality is the right check.
  EXPECT_EQ(n.at({0, 0, 0}), (0.0f / 255.0f - 0.485f) / 0.229f);
  EXPECT_EQ(n.at({1, 0, 1}), (102.0f / 255.0f - 0.456f) / 0.224f);
  EXPECT_EQ(n.at({2, 0, 0}), (255.0f / 255.0f - 0.406f) / 0.225f);
  EXPECT_THROW(image_to_tensor(Image::blank(2, 2, 1)), ImageError);
}

}  // namespace
}  // namespace omniloc
