// Unwrapping a synthetic omni image drawn in polar coordinates, and recovering its mirror circle.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <numbers>

#include "imaging/unwrap.h"

namespace omniloc {
namespace {

constexpr double kPi = std::numbers::pi;

// A smooth RGB pattern over (angle in degrees, counterclockwise on screen from +x; radius in pixels).
struct PolarPattern {
  double r0, r1;
  std::array<double, 3> operator()(double theta_deg, double r) const {
    const double t = theta_deg * kPi / 180;
    return {128 + 100 * std::sin(4 * t), 40 + 180 * (r - r0) / (r1 - r0), 128 + 100 * std::cos(t)};
  }
};

// Draws the pattern inside the ring r0 <= r <= r1 around (cx, cy), a dark camera blob inside r0 and a dark
// background outside r1 (or the pattern everywhere, to check sampling right up to the ring's edges);
// `supersample`^2 samples per pixel make the edges anti-aliased like a real lens.
Image draw_omni(int w, int h, double cx, double cy, const PolarPattern& pattern, int supersample,
                bool pattern_everywhere = false) {
  Image im = Image::blank(w, h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      std::array<double, 3> acc{};
      for (int j = 0; j < supersample; ++j)
        for (int i = 0; i < supersample; ++i) {
          const double px = x - 0.5 + (i + 0.5) / supersample, py = y - 0.5 + (j + 0.5) / supersample;
          const double dx = px - cx, dy = py - cy, r = std::hypot(dx, dy);
          std::array<double, 3> v;
          if (pattern_everywhere) v = pattern(std::atan2(-dy, dx) * 180 / kPi, r);
          else if (r > pattern.r1) v = {8, 8, 8};
          else if (r < pattern.r0) v = {14, 12, 16};
          else v = pattern(std::atan2(-dy, dx) * 180 / kPi, r);
          for (int c = 0; c < 3; ++c) acc[c] += v[c];
        }
      for (int c = 0; c < 3; ++c)
        im.at(x, y)[c] = static_cast<uint8_t>(std::lround(acc[c] / (supersample * supersample)));
    }
  return im;
}

TEST(Unwrap, PanoramaPixelsFollowThePolarPattern) {
  const double cx = 160.3, cy = 151.7;
  const PolarPattern pattern{40, 140};
  const Image omni = draw_omni(320, 300, cx, cy, pattern, 1, true);
  UnwrapParams p{.center_x = cx, .center_y = cy, .inner_radius = 40, .outer_radius = 140, .width = 256,
                 .height = 64, .first_column_deg = 30};
  const Image pano = unwrap(omni, p);
  ASSERT_EQ(pano.width, 256);
  ASSERT_EQ(pano.height, 64);
  // Bilinear interpolation of a pattern this smooth (angular period >= 2 pi 40 / 4 = 63 px) errs by far less
  // than one level; the drawing and the panorama each round once, so 2 levels is the bound.
  double worst = 0;
  for (int v = 0; v < 64; ++v)
    for (int u = 0; u < 256; ++u) {
      const double theta = 30 + 360.0 * u / 256, r = 140 + (40.0 - 140.0) * (v + 0.5) / 64;
      const auto want = pattern(theta, r);
      for (int c = 0; c < 3; ++c) worst = std::max(worst, std::fabs(pano.at(u, v)[c] - want[c]));
    }
  EXPECT_LE(worst, 2.0);
  // Orientation flags: clockwise mirrors the angle, inner-at-top flips the rows.
  p.clockwise = true;
  p.outer_radius_at_top = false;
  const Image flipped = unwrap(omni, p);
  worst = 0;
  for (int v = 0; v < 64; ++v)
    for (int u = 0; u < 256; ++u) {
      const double theta = -(30 + 360.0 * u / 256), r = 40 + (140.0 - 40.0) * (v + 0.5) / 64;
      const auto want = pattern(theta, r);
      for (int c = 0; c < 3; ++c) worst = std::max(worst, std::fabs(flipped.at(u, v)[c] - want[c]));
    }
  EXPECT_LE(worst, 2.0);
}

TEST(Unwrap, MapIsReusableAndChecksTheSourceSize) {
  const PolarPattern pattern{20, 60};
  const Image a = draw_omni(130, 128, 65, 64, pattern, 1);
  UnwrapParams p{.center_x = 65, .center_y = 64, .inner_radius = 20, .outer_radius = 60, .width = 128, .height = 32};
  const UnwrapMap map(p, a.width, a.height);
  EXPECT_EQ(map.apply(a).pixels, unwrap(a, p).pixels);
  EXPECT_THROW(map.apply(Image::blank(64, 64)), ImageError);
  p.outer_radius = 10;
  EXPECT_THROW(UnwrapMap(p, 130, 128), std::invalid_argument);
  // A centre far outside the image reads black everywhere, without touching memory out of range.
  UnwrapParams far{.center_x = -5000, .center_y = 1e6, .inner_radius = 1, .outer_radius = 50, .width = 16, .height = 8};
  const Image black = unwrap(a, far);
  for (uint8_t v : black.pixels) EXPECT_EQ(v, 0);
}

TEST(Unwrap, EstimateRecoversAKnownCircle) {
  // Each edge point is where the grey level crosses halfway between the ray's own levels on either side, and
  // the 4 x 4 supersampled edges are anti-aliased symmetrically, so the crossing is unbiased; 360 rays and a
  // least-squares fit average the rest. Measured worst over the three cases: centre 0.005 px, outer radius
  // 0.008 px, inner radius 0.017 px, fit rms 0.061 px. 0.1 px (0.15 px rms) is 5x that and still fails the
  // previous fixed-threshold estimate (outer radius 0.36 px too large, centre 0.11 px off).
  struct Case {
    int w, h;
    double cx, cy, r0, r1;
  };
  for (const Case& c : {Case{480, 480, 241.3, 236.7, 45, 200}, Case{640, 480, 330.8, 238.2, 60, 225},
                        Case{300, 260, 149.5, 131.2, 22, 110}}) {
    const Image omni = draw_omni(c.w, c.h, c.cx, c.cy, PolarPattern{c.r0, c.r1}, 4);
    const MirrorCircle m = estimate_mirror_circle(omni);
    EXPECT_NEAR(m.center_x, c.cx, 0.1) << c.w;
    EXPECT_NEAR(m.center_y, c.cy, 0.1) << c.w;
    EXPECT_NEAR(m.outer_radius, c.r1, 0.1) << c.w;
    EXPECT_TRUE(m.inner_from_blob);
    EXPECT_NEAR(m.inner_radius, c.r0, 0.1) << c.w;
    EXPECT_LT(m.rms_residual, 0.15);
  }
}

TEST(Unwrap, EstimateIgnoresRingsInsideTheBlobAndNoise) {
  // A camera's reflection is not flat: a lighter ring inside the dark blob (as the synthetic renderer draws
  // one, 40 levels above the blob, at 0.8 of its radius) made the first bright sample outwards the "edge"
  // (the previous estimate: 10.06 px short here). Add the ring and +-6 levels of uniform noise; the blob's
  // edge is found from outside, where the angular median profile is back at the blob's level. Measured:
  // inner radius 0.008 px off, centre 0.010 px, outer 0.001 px; 0.3 px leaves room for another noise draw.
  const double cx = 200.6, cy = 190.3, r0 = 48, r1 = 170;
  Image omni = draw_omni(400, 380, cx, cy, PolarPattern{r0, r1}, 2);
  uint32_t state = 12345;
  for (int y = 0; y < omni.height; ++y)
    for (int x = 0; x < omni.width; ++x) {
      const double r = std::hypot(x - cx, y - cy);
      const double ring = r < r0 ? std::max(0.0, 1.0 - std::fabs(r - 0.8 * r0) / 4.0) * 40 : 0.0;
      state = state * 1664525u + 1013904223u;
      const double noise = (static_cast<double>(state >> 8) / (1u << 24) - 0.5) * 12;
      for (int c = 0; c < 3; ++c)
        omni.at(x, y)[c] = static_cast<uint8_t>(std::clamp(std::lround(omni.at(x, y)[c] + ring + noise), 0L, 255L));
    }
  const MirrorCircle m = estimate_mirror_circle(omni);
  EXPECT_TRUE(m.inner_from_blob);
  EXPECT_NEAR(m.inner_radius, r0, 0.3);
  EXPECT_NEAR(m.center_x, cx, 0.3);
  EXPECT_NEAR(m.center_y, cy, 0.3);
  EXPECT_NEAR(m.outer_radius, r1, 0.3);
}

TEST(Unwrap, EstimateFallsBackOrFailsClearly) {
  // No dark centre: the inner radius is the stated fraction of the outer one.
  Image omni = draw_omni(200, 200, 100, 100, PolarPattern{0.0, 80}, 2);
  const MirrorCircle m = estimate_mirror_circle(omni);
  EXPECT_FALSE(m.inner_from_blob);
  EXPECT_NEAR(m.inner_radius, 0.25 * m.outer_radius, 1e-9);
  EXPECT_NEAR(m.outer_radius, 80, 1.0);
  // A uniform image has no circle.
  EXPECT_THROW(estimate_mirror_circle(Image::blank(100, 100, 3, 90)), ImageError);
  EXPECT_THROW(estimate_mirror_circle(Image::blank(4, 4)), ImageError);
}

}  // namespace
}  // namespace omniloc
