// The six augmentation effects against hand-computed pixels, rotation exactness and determinism.
#include <gtest/gtest.h>

#include <set>

#include "engine/random.h"
#include "imaging/augment.h"

namespace omniloc::augment {
namespace {

Image grey(int w, int h, uint8_t v) { return Image::blank(w, h, 3, v); }

Image random_image(int w, int h, uint64_t seed) {
  Rng rng(seed);
  Image im = Image::blank(w, h);
  for (uint8_t& p : im.pixels) p = static_cast<uint8_t>(rng.uniform_int(256));
  return im;
}

TEST(Augment, SpotProfileAtHandComputedPixels) {
  // Spot at (4, 2), diameter 8 (R = 4), +160 on grey 50: gain = 160 * 0.5 * (1 + cos(pi d / 4)).
  Image im = grey(9, 5, 50);
  add_spot(im, {.center_x = 4, .center_y = 2, .diameter = 8, .intensity = 160});
  EXPECT_EQ(im.at(4, 2)[0], 210);  // d = 0: full +160
  EXPECT_EQ(im.at(6, 2)[1], 130);  // d = 2 = R/2: +80
  EXPECT_EQ(im.at(4, 0)[2], 130);
  EXPECT_EQ(im.at(5, 3)[0], 166);  // d = sqrt 2: 80 * (1 + cos(1.110721)) = 115.554
  EXPECT_EQ(im.at(8, 2)[0], 50);   // d = R: nothing
  EXPECT_EQ(im.at(0, 0)[0], 50);
  // Clamped at 255 and 0.
  Image bright = grey(9, 5, 200);
  add_spot(bright, {.center_x = 4, .center_y = 2, .diameter = 8, .intensity = 160});
  EXPECT_EQ(bright.at(4, 2)[0], 255);
  Image dark = grey(9, 5, 50);
  add_spot(dark, {.center_x = 4, .center_y = 2, .diameter = 8, .intensity = -160});
  EXPECT_EQ(dark.at(4, 2)[0], 0);
  EXPECT_EQ(dark.at(6, 2)[0], 0);         // 50 - 80 clamps
  EXPECT_EQ(dark.at(5, 3)[0], 0);         // 50 - 115.6 clamps
  EXPECT_EQ(dark.at(7, 2)[0], 27);        // d = 3: 50 - 80 * (1 + cos(3 pi / 4)) = 50 - 23.43
}

TEST(Augment, SpotsWrapAroundThePanorama) {
  // A spot centred on column 0 of a 360-degree strip also lights column 8 (distance 1 through the seam):
  // 50 + 80 * (1 + cos(pi / 4)) = 186.57.
  Image im = grey(9, 3, 50);
  add_spot(im, {.center_x = 0, .center_y = 1, .diameter = 8, .intensity = 160});
  EXPECT_EQ(im.at(8, 1)[0], 187);
  EXPECT_EQ(im.at(1, 1)[0], 187);
  Image flat = grey(9, 3, 50);
  add_spot(flat, {.center_x = 0, .center_y = 1, .diameter = 8, .intensity = 160}, false);
  EXPECT_EQ(flat.at(8, 1)[0], 50);
  // A spot wider than the strip touches each pixel once (distance to the nearest copy of the centre).
  Image wide = grey(4, 1, 0);
  add_spot(wide, {.center_x = 0, .center_y = 0, .diameter = 40, .intensity = 100});
  // d = 0, 1, 2, 1 with R = 20: 100 * 0.5 * (1 + cos(pi d / 20)).
  EXPECT_EQ(wide.at(0, 0)[0], 100);
  EXPECT_EQ(wide.at(1, 0)[0], 99);  // 99.38
  EXPECT_EQ(wide.at(2, 0)[0], 98);  // 97.55
  EXPECT_EQ(wide.at(3, 0)[0], 99);
}

TEST(Augment, DrawnSpotsStayInTheStatedRanges) {
  Rng rng(7);
  SpotOptions so{.intensities = {160}};
  std::set<int> counts, diameters;
  for (int i = 0; i < 2000; ++i) {
    const auto spots = draw_spots(rng, 512, 128, so, 145);
    counts.insert(static_cast<int>(spots.size()));
    for (const Spot& s : spots) {
      diameters.insert(static_cast<int>(s.diameter));
      EXPECT_GE(s.center_x, 0);
      EXPECT_LT(s.center_x, 512);
      EXPECT_GE(s.center_y, 0);
      EXPECT_LT(s.center_y, 128);
      EXPECT_EQ(s.intensity, 145);
    }
  }
  EXPECT_EQ(counts, (std::set<int>{1, 2, 3}));
  EXPECT_EQ(*diameters.begin(), 15);
  EXPECT_EQ(*diameters.rbegin(), 40);
  EXPECT_EQ(diameters.size(), 26u);
}

TEST(Augment, BrightnessDarknessCurves) {
  Image im = Image::blank(4, 1);
  im.pixels = {0, 0, 0, 100, 100, 100, 200, 200, 200, 255, 255, 255};
  // I + 0.5 (255 - I): 127.5 -> 128 (ties away from zero), 177.5 -> 178, 227.5 -> 228, 255.
  EXPECT_EQ(brighten(im, 0.5).pixels, (std::vector<uint8_t>{128, 128, 128, 178, 178, 178, 228, 228, 228, 255, 255, 255}));
  // I + 0.2 (255 - I): 51, 131, 211, 255.
  EXPECT_EQ(brighten(im, 0.2).pixels[3], 131);
  // I (1 - 0.5): 0, 50, 100, 127.5 -> 128.
  EXPECT_EQ(darken(im, 0.5).pixels, (std::vector<uint8_t>{0, 0, 0, 50, 50, 50, 100, 100, 100, 128, 128, 128}));
  EXPECT_EQ(darken(im, 0.35).pixels[6], 130);  // 200 * 0.65
}

TEST(Augment, ContrastFormula) {
  Image im = Image::blank(5, 1, 1);
  im.pixels = {0, 10, 64, 100, 200};
  // 64 + 1.5 (I - 64): -32 -> 0, -17 -> 0, 64, 118, 268 -> 255.
  EXPECT_EQ(adjust_contrast(im, 1.5).pixels, (std::vector<uint8_t>{0, 0, 64, 118, 255}));
  // 64 + 0.5 (I - 64): 32, 37, 64, 82, 132.
  EXPECT_EQ(adjust_contrast(im, 0.5).pixels, (std::vector<uint8_t>{32, 37, 64, 82, 132}));
  // 64 + 0.75 (I - 64): 16, 23.5 -> 24, 64, 91, 166.
  EXPECT_EQ(adjust_contrast(im, 0.75).pixels, (std::vector<uint8_t>{16, 24, 64, 91, 166}));
}

TEST(Augment, SaturationFormula) {
  Image im = Image::blank(3, 1);
  im.pixels = {200, 100, 50, 90, 90, 90, 10, 40, 160};
  // (200,100,50): V 200, S 0.75, H 20 deg. S 0.375 -> min 125, G = 200 (1 - 0.375 * 2/3) = 150.
  const Image half = scale_saturation(im, 0.5);
  EXPECT_EQ(std::vector<uint8_t>(half.pixels.begin(), half.pixels.begin() + 3), (std::vector<uint8_t>{200, 150, 125}));
  // S 1.5 clamps to 1: min 0, G = 200 (1 - 2/3) = 66.67 -> 67.
  const Image twice = scale_saturation(im, 2.0);
  EXPECT_EQ(std::vector<uint8_t>(twice.pixels.begin(), twice.pixels.begin() + 3), (std::vector<uint8_t>{200, 67, 0}));
  // Grey has no saturation to scale.
  EXPECT_EQ(twice.pixels[3], 90);
  EXPECT_EQ(twice.pixels[5], 90);
  // (10,40,160): V 160, S 0.9375, H = 4 + (10-40)/150 = 3.8 sextants. x0.25: S 0.234375, min 122.5 -> 123,
  // G = 160 (1 - 0.234375 * 0.8) = 130.
  const Image quarter = scale_saturation(im, 0.25);
  EXPECT_EQ(std::vector<uint8_t>(quarter.pixels.begin() + 6, quarter.pixels.end()), (std::vector<uint8_t>{123, 130, 160}));
  // s = 1 is the identity on every colour: the HSV round trip is exact in double.
  const Image rnd = random_image(128, 64, 3);
  EXPECT_EQ(scale_saturation(rnd, 1.0).pixels, rnd.pixels);
}

TEST(Augment, RotationShiftsAndReturnsExactly) {
  EXPECT_EQ(rotation_shift_columns(1, 512), 14);    // 14.22
  EXPECT_EQ(rotation_shift_columns(2, 512), 28);    // 28.44
  EXPECT_EQ(rotation_shift_columns(9, 512), 128);   // 90 degrees, exactly a quarter
  EXPECT_EQ(rotation_shift_columns(18, 512), 256);
  EXPECT_EQ(rotation_shift_columns(35, 512), 498);  // 497.78
  EXPECT_EQ(rotation_shift_columns(36, 512), 0);
  const Image im = random_image(512, 4, 11);
  const Image r1 = rotate_panorama(im, 1);
  for (int u = 0; u < 512; ++u) EXPECT_EQ(r1.at(u, 2)[1], im.at((u + 14) % 512, 2)[1]) << u;
  EXPECT_EQ(rotate_panorama(im, 36).pixels, im.pixels);
  // 36 steps of 10 degrees, each from the previous copy, come back to the original exactly.
  Image chained = im;
  for (int i = 0; i < 36; ++i) chained = rotate_panorama_between(chained, i, i + 1);
  EXPECT_EQ(chained.pixels, im.pixels);
  // And stepping matches rotating straight to the same step.
  Image part = im;
  for (int i = 0; i < 7; ++i) part = rotate_panorama_between(part, i, i + 1);
  EXPECT_EQ(part.pixels, rotate_panorama(im, 7).pixels);
}

TEST(Augment, CopiesAreDeterministicAndCounted) {
  const Image im = random_image(64, 16, 5);
  const AugmentOptions opt;
  const int expected[] = {5, 5, 6, 5, 5, 35};
  for (Effect e : kAllEffects) {
    const auto a = make_copies(im, e, opt, 1234);
    const auto b = make_copies(im, e, opt, 1234);
    ASSERT_EQ(static_cast<int>(a.size()), expected[effect_dataset_index(e) - 1]) << effect_name(e);
    EXPECT_EQ(copies_per_image(e, opt), static_cast<int>(a.size()));
    std::set<std::string> tags;
    for (size_t i = 0; i < a.size(); ++i) {
      EXPECT_EQ(a[i].tag, b[i].tag);
      EXPECT_EQ(a[i].image.pixels, b[i].image.pixels) << effect_name(e) << " " << a[i].tag;
      EXPECT_NE(a[i].image.pixels, im.pixels) << a[i].tag;
      tags.insert(a[i].tag);
    }
    EXPECT_EQ(tags.size(), a.size()) << "tags must be unique";
  }
  EXPECT_EQ(make_copies(im, Effect::Spotlights, opt, 1)[0].tag, "spot160");
  EXPECT_EQ(make_copies(im, Effect::Shadows, opt, 1)[4].tag, "shadow100");
  EXPECT_EQ(make_copies(im, Effect::BrightnessDarkness, opt, 1)[3].tag, "dark020");
  EXPECT_EQ(make_copies(im, Effect::Contrast, opt, 1)[1].tag, "contrast075");
  EXPECT_EQ(make_copies(im, Effect::Saturation, opt, 1)[4].tag, "sat250");
  const auto rot = make_copies(im, Effect::Rotation, opt, 1);
  EXPECT_EQ(rot[0].tag, "rot010");
  EXPECT_EQ(rot[34].tag, "rot350");
  EXPECT_NEAR(rot[2].heading_change_rad, 30 * 3.14159265358979 / 180, 1e-12);
  // Another seed moves the spots; another image key gives another seed.
  EXPECT_NE(make_copies(im, Effect::Spotlights, opt, 1)[0].image.pixels,
            make_copies(im, Effect::Spotlights, opt, 2)[0].image.pixels);
  EXPECT_NE(image_seed(1, "a/b.jpeg"), image_seed(1, "a/c.jpeg"));
  EXPECT_EQ(image_seed(1, "a/b.jpeg"), image_seed(1, "a/b.jpeg"));
  AugmentOptions thirty;
  thirty.rotations = 30;
  EXPECT_EQ(make_copies(im, Effect::Rotation, thirty, 1).size(), 30u);
  thirty.rotations = 36;
  EXPECT_THROW(make_copies(im, Effect::Rotation, thirty, 1), std::invalid_argument);
}

}  // namespace
}  // namespace omniloc::augment
