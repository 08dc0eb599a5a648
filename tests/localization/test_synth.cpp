// The synthetic building: plan, trajectories, renderer, lighting and the omnidirectional camera.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <set>

#include "common/test_util.h"
#include "imaging/unwrap.h"
#include "localization/dataset.h"
#include "localization/synth/lighting.h"
#include "localization/synth/render.h"
#include "localization/synth/trajectory.h"

namespace omniloc::synth {
namespace {

TEST(SynthBuilding, NineFreiburgRoomsTileThePlan) {
  const Building b = make_freiburg_like_building(1);
  std::vector<std::string> names;
  for (const auto& r : b.rooms) names.push_back(r.name);
  EXPECT_EQ(names, kFreiburgRooms);  // label order = sorted folder order
  for (size_t i = 0; i < b.rooms.size(); ++i)
    for (size_t j = i + 1; j < b.rooms.size(); ++j) {
      const Rect &p = b.rooms[i].rect, &q = b.rooms[j].rect;
      const bool overlap = p.x0 < q.x1 && q.x0 < p.x1 && p.y0 < q.y1 && q.y0 < p.y1;
      EXPECT_FALSE(overlap) << b.rooms[i].name << " overlaps " << b.rooms[j].name;
    }
  // Every room has a distinct wall paint (the coarse cue rooms are learnt from).
  std::set<std::tuple<int, int, int>> paints;
  for (const auto& r : b.rooms)
    paints.insert({int(r.style.wall.r * 20), int(r.style.wall.g * 20), int(r.style.wall.b * 20)});
  EXPECT_EQ(paints.size(), b.rooms.size());
}

TEST(SynthTrajectory, ToursEveryRoomClearOfFurniture) {
  const Building b = make_freiburg_like_building(1);
  for (bool loops : {true, false}) {
    for (double wander : {0.0, 0.12}) {
      TrajectoryOptions o;
      o.room_loops = loops;
      o.lateral_amplitude = wander;
      o.step = 0.1;
      const auto poses = make_trajectory(b, o);
      std::set<int> rooms;
      for (size_t i = 0; i < poses.size(); ++i) {
        rooms.insert(poses[i].room);
        if (i > 0) {
          EXPECT_GT(poses[i].time, poses[i - 1].time);
          // Consecutive poses are about one step apart (the wander bends the path a little).
          EXPECT_LT(std::hypot(poses[i].x - poses[i - 1].x, poses[i].y - poses[i - 1].y), 0.1 * 1.5);
        }
      }
      EXPECT_EQ(rooms.size(), 9u) << "loops " << loops << " wander " << wander;
      // 0.25 m: about a robot's radius; the plan leaves 0.35 m at its tightest point.
      EXPECT_GE(min_clearance(b, poses), 0.25) << "loops " << loops << " wander " << wander;
    }
  }
  TrajectoryOptions full;
  const auto poses = make_trajectory(b, full);
  double length = 0;
  for (size_t i = 1; i < poses.size(); ++i)
    length += std::hypot(poses[i].x - poses[i - 1].x, poses[i].y - poses[i - 1].y);
  // Long enough for several hundred map images at 0.2 m (the paper's map has 556).
  EXPECT_GT(length, 100.0);
}

TEST(SynthLighting, SunEntersThroughWindowsOnly) {
  const Building b = make_freiburg_like_building(1);
  const LightingModel sunny = lighting_for(Condition::Sunny);
  const double dx = std::cos(sunny.sun_azimuth), dy = std::sin(sunny.sun_azimuth), te = std::tan(sunny.sun_elevation);
  // Worked by hand (docs/synthetic_building.md): from this kitchen floor point the sun ray meets the south wall
  // 3 m away at 1.40 m height, inside the window x in [-11, -9.5], z in [0.9, 2.2], passing over the counter.
  EXPECT_TRUE(sun_reaches(b, {-11.02, -5.0 + 3.0 * -dy, 0.0}, dx, dy, te));
  // Just behind the counter the ray meets the wall below the window sill: shadow.
  EXPECT_FALSE(sun_reaches(b, {-10.5, -4.1, 0.0}, dx, dy, te));
  // The north offices' windows face away from the sun.
  EXPECT_FALSE(sun_reaches(b, {-10.25, 3.5, 0.0}, dx, dy, te));
  // The voxel grid agrees with the exact test away from shadow edges.
  const SunMap map(b, sunny.sun_azimuth, sunny.sun_elevation);
  EXPECT_GT(map.visibility({-11.02, -5.0 + 3.0 * -dy, 0.0}), 0.99f);
  EXPECT_LT(map.visibility({-10.25, 3.5, 0.0}), 0.01f);
}

TEST(SynthRender, DeterministicAndHeadingShiftsColumns) {
  const Building b = make_freiburg_like_building(7);
  const PanoramaCamera cam;
  const Renderer r1(b, lighting_for(Condition::Cloudy), cam, 7), r2(b, lighting_for(Condition::Cloudy), cam, 7);
  const Image a = r1.render(-6.0, 3.0, 0.4), a2 = r2.render(-6.0, 3.0, 0.4);
  EXPECT_EQ(a.pixels, a2.pixels);
  const Building other = make_freiburg_like_building(8);
  const Renderer r3(other, lighting_for(Condition::Cloudy), cam, 8);
  EXPECT_NE(r3.render(-6.0, 3.0, 0.4).pixels, a.pixels);

  // Turning left by 16 columns' worth shifts the panorama by 16 columns: column c of the turned view is
  // column c + 16 of the first. (Equal up to the last bit of the trigonometry and the exposure sum: at most
  // one 8-bit level, on a handful of pixels.)
  const int k = 16;
  const Image t = r1.render(-6.0, 3.0, 0.4 - 2 * std::numbers::pi * k / cam.width);
  int worst = 0;
  size_t differing = 0;
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x)
      for (int ch = 0; ch < 3; ++ch) {
        const int d = std::abs(int(t.at(x, y)[ch]) - int(a.at((x + k) % cam.width, y)[ch]));
        worst = std::max(worst, d);
        differing += d != 0;
      }
  EXPECT_LE(worst, 1);
  EXPECT_LT(differing, size_t(cam.width * cam.height * 3 / 100));
}

// Zero-mean, unit-variance grey correlation: insensitive to a global gain (what the camera's exposure and the
// network's normalisation undo), sensitive to light that changes the picture's structure.
double grey_correlation(const Image& p, const Image& q) {
  const size_t n = size_t(p.width) * p.height;
  std::vector<double> a(n), b(n);
  double ma = 0, mb = 0;
  for (size_t i = 0; i < n; ++i) {
    a[i] = 0.299 * p.pixels[i * 3] + 0.587 * p.pixels[i * 3 + 1] + 0.114 * p.pixels[i * 3 + 2];
    b[i] = 0.299 * q.pixels[i * 3] + 0.587 * q.pixels[i * 3 + 1] + 0.114 * q.pixels[i * 3 + 2];
    ma += a[i];
    mb += b[i];
  }
  ma /= n;
  mb /= n;
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < n; ++i) {
    sab += (a[i] - ma) * (b[i] - mb);
    saa += (a[i] - ma) * (a[i] - ma);
    sbb += (b[i] - mb) * (b[i] - mb);
  }
  return sab / std::sqrt(saa * sbb + 1e-12);
}

// Per-image statistics of the three lightings at the same poses, the properties the lighting models are meant
// to have (docs/synthetic_building.md): night is dimmer and warmer than cloudy but still lit (the lamps), sunny
// clips (glare: pixels at 255), has harder edges (sun patches and shadows: larger local contrast) and washes
// colours out (lower HSV saturation). Whether they make sunny the hardest condition for a model trained on
// cloudy is measured by the evaluation (the README's demo figures); this checks the images' side cheaply.
struct LightStats {
  double mean = 0, clipped = 0, saturation = 0, contrast = 0, red = 0, blue = 0;
};
LightStats stats_of(const Image& im) {
  LightStats s;
  const size_t n = size_t(im.width) * im.height;
  for (size_t i = 0; i < n; ++i) {
    const uint8_t* p = &im.pixels[i * 3];
    const int mx = std::max({p[0], p[1], p[2]}), mn = std::min({p[0], p[1], p[2]});
    s.mean += (p[0] + p[1] + p[2]) / 3.0;
    s.red += p[0];
    s.blue += p[2];
    s.clipped += mx == 255;
    s.saturation += mx > 0 ? double(mx - mn) / mx : 0.0;
  }
  // Local contrast: mean absolute grey difference to the right and lower neighbours, in 8-bit levels.
  auto grey = [&](int x, int y) {
    const uint8_t* p = im.at(x, y);
    return 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2];
  };
  for (int y = 0; y + 1 < im.height; ++y)
    for (int x = 0; x + 1 < im.width; ++x)
      s.contrast += std::fabs(grey(x, y) - grey(x + 1, y)) + std::fabs(grey(x, y) - grey(x, y + 1));
  s.contrast /= double(im.width - 1) * (im.height - 1);
  s.mean /= n;
  s.clipped /= n;
  s.saturation /= n;
  s.red /= n;
  s.blue /= n;
  return s;
}

TEST(SynthLighting, NightDimWarmAndLitSunnyClipsWithHardEdgesAndWashesOut) {
  const Building b = make_freiburg_like_building(1);
  const PanoramaCamera cam;
  const Renderer cloudy(b, lighting_for(Condition::Cloudy), cam, 1), night(b, lighting_for(Condition::Night), cam, 1),
      sunny(b, lighting_for(Condition::Sunny), cam, 1);
  TrajectoryOptions o;
  o.step = 0.1;
  const auto poses = make_trajectory(b, o);
  LightStats c_sum, n_sum, s_sum;
  double night_change = 0, sunny_change = 0;
  int n = 0;
  const size_t stride = poses.size() / 24;
  for (size_t i = 0; i < poses.size(); i += stride) {
    const auto& p = poses[i];
    const Image c = cloudy.render(p.x, p.y, p.heading), ni = night.render(p.x, p.y, p.heading),
                s = sunny.render(p.x, p.y, p.heading);
    night_change += 1 - grey_correlation(c, ni);
    sunny_change += 1 - grey_correlation(c, s);
    for (auto [sum, im] : {std::pair<LightStats*, const Image*>{&c_sum, &c}, {&n_sum, &ni}, {&s_sum, &s}}) {
      const LightStats st = stats_of(*im);
      sum->mean += st.mean;
      sum->clipped += st.clipped;
      sum->saturation += st.saturation;
      sum->contrast += st.contrast;
      sum->red += st.red;
      sum->blue += st.blue;
    }
    ++n;
  }
  for (LightStats* sum : {&c_sum, &n_sum, &s_sum}) {
    sum->mean /= n;
    sum->clipped /= n;
    sum->saturation /= n;
    sum->contrast /= n;
    sum->red /= n;
    sum->blue /= n;
  }
  std::printf("over %d poses (cloudy / night / sunny): mean level %.1f / %.1f / %.1f; clipped %.4f / %.4f / %.4f; "
              "saturation %.3f / %.3f / %.3f; local contrast %.2f / %.2f / %.2f; red/blue %.3f / %.3f / %.3f; "
              "1 - grey correlation with cloudy: night %.3f, sunny %.3f\n",
              n, c_sum.mean, n_sum.mean, s_sum.mean, c_sum.clipped, n_sum.clipped, s_sum.clipped, c_sum.saturation,
              n_sum.saturation, s_sum.saturation, c_sum.contrast, n_sum.contrast, s_sum.contrast,
              c_sum.red / c_sum.blue, n_sum.red / n_sum.blue, s_sum.red / s_sum.blue, night_change / n,
              sunny_change / n);
  // Tolerances: each property is a model parameter's direct effect, so the bounds sit well inside the measured
  // values (the docs list them) and a retuning that loses a property fails, one that shifts it a little does not.
  // Night: dimmer (the camera's gain cannot make up for the lamps being weaker than daylight), but lit: more
  // than half cloudy's mean level (not a black image), and warmer (more red against blue than daylight).
  // (Measured: 0.93 of cloudy's level, red/blue 1.07 times cloudy's.)
  EXPECT_LT(n_sum.mean, 0.95 * c_sum.mean);
  EXPECT_GT(n_sum.mean, 0.5 * c_sum.mean);
  EXPECT_GT(n_sum.red / n_sum.blue, 1.03 * (c_sum.red / c_sum.blue));
  // Sunny: glare clips many pixels, sun patches and shadows raise the local contrast, colours wash out.
  // (Measured: 16.9 % clipped against 0.2 %, contrast 1.20 times cloudy's, saturation 0.49 times.)
  EXPECT_GT(s_sum.clipped, 3 * c_sum.clipped + 0.01);
  EXPECT_GT(s_sum.contrast, 1.1 * c_sum.contrast);
  EXPECT_LT(s_sum.saturation, 0.8 * c_sum.saturation);
}

TEST(SynthOmni, UnwrapRecoversTheRenderersPanorama) {
  const Building b = make_freiburg_like_building(3);
  const PanoramaCamera cam;
  const Renderer r(b, lighting_for(Condition::Cloudy), cam, 3);
  const OmniCamera omni_cam;
  const OmniProjector projector(omni_cam, cam.width, cam.height);
  const OmniCameraGeometry g = geometry_of(omni_cam, cam.width);
  UnwrapParams p;
  p.center_x = g.center_x;
  p.center_y = g.center_y;
  p.inner_radius = g.inner_radius;
  p.outer_radius = g.outer_radius;
  p.first_column_deg = g.first_column_deg;
  p.clockwise = g.clockwise;
  p.outer_radius_at_top = g.outer_radius_at_top;
  const UnwrapMap map(p, omni_cam.width, omni_cam.height);
  double total = 0;
  int n = 0;
  for (const auto& [x, y, h] : std::vector<std::array<double, 3>>{{-6, 3, 0.4}, {-10, -3, 2.0}, {4, 0, -1.0}}) {
    const Image pano = r.render(x, y, h);
    const Image back = map.apply(projector.project(pano, 1, 0.0f));
    ASSERT_EQ(back.width, pano.width);
    ASSERT_EQ(back.height, pano.height);
    double sum = 0;
    for (size_t k = 0; k < pano.pixels.size(); ++k) sum += std::abs(int(back.pixels[k]) - int(pano.pixels[k]));
    const double mad = sum / pano.pixels.size();
    std::printf("pose (%.1f, %.1f, %.1f): mean |unwrap(omni(pano)) - pano| = %.2f levels\n", x, y, h, mad);
    total += mad;
    ++n;
  }
  // Two bilinear resamplings (pano -> annulus -> pano) blur edges, and the inner rows are squeezed into a
  // circle of 2 pi 50 = 314 pixels for 512 columns; a wrong centre, angle offset or direction would give
  // differences of tens of levels, so 6 levels on average separates the two cases with margin.
  EXPECT_LT(total / n, 6.0);
}

TEST(SynthOmni, MirrorCircleEstimateFindsTheCamera) {
  const Building b = make_freiburg_like_building(3);
  const PanoramaCamera cam;
  const OmniCamera omni_cam;
  for (Condition c : {Condition::Cloudy, Condition::Night, Condition::Sunny}) {
    const Renderer r(b, lighting_for(c), cam, 3);
    const Image omni = panorama_to_omni(r.render(-1.5, 3.0, 1.0), omni_cam, 5, lighting_for(c).noise_sigma);
    const MirrorCircle m = estimate_mirror_circle(omni);
    const OmniCameraGeometry g = geometry_of(omni_cam, cam.width);
    // 2 px: the estimate's stated accuracy on a clean disc (docs/unwrap.md), here with noise and the dark
    // night image.
    EXPECT_NEAR(m.center_x, g.center_x, 2.0) << condition_name(c);
    EXPECT_NEAR(m.center_y, g.center_y, 2.0) << condition_name(c);
    EXPECT_NEAR(m.outer_radius, g.outer_radius, 2.0) << condition_name(c);
  }
}

}  // namespace
}  // namespace omniloc::synth
