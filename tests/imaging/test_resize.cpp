// Bilinear resize against PyTorch's F.interpolate(bilinear, align_corners=False, antialias=False), and crop.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstring>

#include "common/test_util.h"
#include "engine/random.h"
#include "engine/safetensors.h"
#include "imaging/resize.h"

namespace omniloc {
namespace {

Image random_image(int w, int h, int c, uint64_t seed) {
  Rng rng(seed);
  Image im = Image::blank(w, h, c);
  for (uint8_t& p : im.pixels) p = static_cast<uint8_t>(rng.uniform_int(256));
  return im;
}

TEST(Resize, MatchesTorchInterpolateBilinear) {
  ASSERT_TRUE(test::have_torch());
  struct Case {
    int w, h, c, out_w, out_h;
  };
  const std::vector<Case> cases = {{7, 5, 3, 13, 11},   {64, 32, 3, 20, 9},  {50, 20, 1, 512, 128},
                                   {640, 160, 3, 512, 128}, {1, 1, 3, 4, 3}, {9, 1, 3, 4, 2}, {33, 17, 3, 33, 8}};
  const std::string dir = test::temp_dir();
  SafetensorsFile in;
  std::vector<Image> images;
  for (size_t i = 0; i < cases.size(); ++i) {
    const Case& k = cases[i];
    images.push_back(random_image(k.w, k.h, k.c, 100 + i));
    RawTensor img{.dtype = DType::U8, .shape = {k.h, k.w, k.c}, .bytes = images.back().pixels};
    RawTensor size{.dtype = DType::I64, .shape = {2}, .bytes = std::vector<uint8_t>(16)};
    const int64_t hw[2] = {k.out_h, k.out_w};
    std::memcpy(size.bytes.data(), hw, 16);
    in.tensors.push_back({"img" + std::to_string(i), img});
    in.tensors.push_back({"size" + std::to_string(i), size});
  }
  write_safetensors(dir + "/in.safetensors", in);
  test::run_python("imaging_resize_oracle.py", {dir + "/in.safetensors", dir + "/out.safetensors"});
  const SafetensorsFile out = read_safetensors(dir + "/out.safetensors");
  for (size_t i = 0; i < cases.size(); ++i) {
    const RawTensor* ref = out.find("out" + std::to_string(i));
    ASSERT_NE(ref, nullptr);
    const std::vector<float> want = ref->to_float_tensor().to_vector();
    const Image got = resize_bilinear(images[i], cases[i].out_w, cases[i].out_h);
    ASSERT_EQ(got.pixels.size(), want.size()) << i;
    // We round PyTorch's float result to the nearest level: 0.5 apart at most, plus 1e-3 for the float
    // rounding differences of the two computations (which may flip a tie).
    double worst = 0;
    for (size_t j = 0; j < want.size(); ++j) worst = std::max(worst, std::fabs(got.pixels[j] - double(want[j])));
    EXPECT_LE(worst, 0.5 + 1e-3) << "case " << i;
  }
}

// The in-place form (the Localizer's per-query resize) gives the same bytes as resize_bilinear (itself checked
// against PyTorch above), reuses the buffer it was given once that is big enough, and refuses aliasing.
TEST(Resize, IntoABufferEqualsResizeBilinearAndReusesIt) {
  Image out;
  const uint8_t* buffer = nullptr;
  for (int round = 0; round < 2; ++round)
    for (const auto& [w, h, ow, oh] : {std::array<int, 4>{512, 128, 256, 64}, {64, 32, 20, 9}, {40, 20, 40, 20}}) {
      const Image src = random_image(w, h, 3, 9 + w);
      resize_bilinear_into(src, ow, oh, out);
      const Image want = resize_bilinear(src, ow, oh);
      ASSERT_EQ(out.width, ow);
      ASSERT_EQ(out.height, oh);
      ASSERT_EQ(out.pixels, want.pixels) << w << "x" << h << " -> " << ow << "x" << oh;
      if (round == 0 && w == 512) buffer = out.pixels.data();
    }
  EXPECT_EQ(out.pixels.data(), buffer) << "the largest image's buffer should have been kept";
  Image same = random_image(8, 8, 3, 1);
  EXPECT_THROW(resize_bilinear_into(same, 4, 4, same), std::invalid_argument);
  EXPECT_THROW(resize_bilinear_into(same, 0, 4, out), std::invalid_argument);
}

TEST(Resize, CropCopiesTheWindowAndChecksBounds) {
  const Image im = random_image(10, 6, 3, 1);
  const Image c = crop(im, 3, 2, 4, 3);
  ASSERT_EQ(c.width, 4);
  ASSERT_EQ(c.height, 3);
  for (int y = 0; y < 3; ++y)
    for (int x = 0; x < 4; ++x)
      for (int k = 0; k < 3; ++k) EXPECT_EQ(c.at(x, y)[k], im.at(x + 3, y + 2)[k]);
  EXPECT_THROW(crop(im, 7, 0, 4, 1), std::invalid_argument);
  EXPECT_THROW(crop(im, -1, 0, 2, 2), std::invalid_argument);
  EXPECT_THROW(crop(im, 0, 0, 0, 2), std::invalid_argument);
  EXPECT_THROW(resize_bilinear(im, 0, 5), std::invalid_argument);
}

}  // namespace
}  // namespace omniloc
