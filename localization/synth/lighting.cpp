// Lighting models and the sun's visibility grid.
#include "localization/synth/lighting.h"

#include <cmath>
#include <numbers>

#include "localization/synth/ray.h"

namespace omniloc::synth {

LightingModel lighting_for(Condition c) {
  LightingModel m;
  m.condition = c;
  switch (c) {
    case Condition::Cloudy:
      m.ambient = 0.82f;
      m.window_glow = 0.30f;
      m.window_emission = {0.92f, 0.95f, 1.0f};
      m.exposure = 1.0f;
      m.noise_sigma = 1.5f;
      break;
    case Condition::Night:
      // Office lamps (warm white, ~3000 K) with the light they bounce off walls and ceiling (ambient), so the
      // rooms are well lit but dimmer than daylight; the windows are dark grey, darker than the walls: the
      // outside at night (street lamps, the neighbouring buildings) and the lit room mirrored in the glass.
      // The camera's gain is up (more noise) and makes up for most but not all of the dimmer light (exposure
      // 0.95: about 7 % darker than by day; at 0.92, 10 % darker, the demo's models lost up to 29 points on
      // night, far more than the paper's networks do, and more than on sunny).
      m.ambient = 0.65f;
      m.window_glow = 0.0f;
      m.window_emission = {0.52f, 0.52f, 0.51f};
      m.lamp_power = 0.6f;
      m.lamp_color = {1.0f, 0.92f, 0.82f};
      m.exposure = 0.95f;
      m.noise_sigma = 2.5f;
      break;
    case Condition::Sunny:
      // From the south-south-east, fairly low (a morning sun): it reaches deep into the south rooms and clips
      // there. The sky is bright everywhere: strong glow near every window, windows far above white with a
      // wide glare, the camera over-exposes (exposure > 1) and its saturation washes colours out. Between the
      // softer setting of session 3 (glow 2.0, power 4.0, exposure 1.05, saturation 0.5, bloom 0.7: sunny only
      // tied with night for one trained model) and a harsher one (glow 2.4, power 4.5, exposure 1.1, saturation
      // 0.45, bloom 0.8); docs/synthetic_building.md has the figures per trained model.
      m.ambient = 1.0f;
      m.window_glow = 2.2f;
      m.window_emission = {4.0f, 4.0f, 3.9f};
      m.sun_power = 4.25f;
      m.sun_azimuth = -65.0 * std::numbers::pi / 180.0;
      m.sun_elevation = 25.0 * std::numbers::pi / 180.0;
      m.exposure = 1.08f;
      m.saturation = 0.47f;
      m.bloom = 0.75f;
      m.noise_sigma = 1.5f;
      break;
  }
  return m;
}

bool sun_reaches(const Building& b, const Vec3& p, double dx, double dy, double tan_elevation) {
  // Nearest blocking or escaping event along the horizontal ray; door openings (below a lintel) are passed.
  double best_t = std::numeric_limits<double>::infinity();
  bool escapes = false;
  for (const auto& w : b.walls) {
    double t, u;
    if (!ray_segment(p.x, p.y, dx, dy, w.a, w.b, &t, &u) || t >= best_t) continue;
    const double z = p.z + t * tan_elevation;
    if (z > b.ceiling_height) continue;  // the ceiling blocks it first; handled below
    if (z < w.z0 || z > w.z1) continue;  // through a doorway
    bool in_window = false;
    if (w.outer)
      for (const auto& win : w.windows)
        if (u >= win.u0 && u <= win.u1 && z >= win.z0 && z <= win.z1) in_window = true;
    best_t = t;
    escapes = in_window;
  }
  for (const auto& box : b.boxes) {
    double t0, t1;
    int axis;
    if (!ray_rect(p.x, p.y, dx, dy, box.rect, &t0, &t1, &axis) || t0 >= best_t) continue;
    if (p.z + t0 * tan_elevation < box.height) {
      best_t = t0;
      escapes = false;
    }
  }
  if (!escapes) return false;
  // The ceiling: the ray must not rise through it before reaching the window.
  return p.z + best_t * tan_elevation <= b.ceiling_height;
}

SunMap::SunMap(const Building& b, double azimuth, double elevation) {
  x0_ = b.bounds.x0;
  y0_ = b.bounds.y0;
  nx_ = static_cast<int>(std::ceil((b.bounds.x1 - b.bounds.x0) / cell_)) + 1;
  ny_ = static_cast<int>(std::ceil((b.bounds.y1 - b.bounds.y0) / cell_)) + 1;
  nz_ = static_cast<int>(std::ceil(b.ceiling_height / zcell_)) + 1;
  values_.assign(static_cast<size_t>(nx_) * ny_ * nz_, 0.0f);
  const double dx = std::cos(azimuth), dy = std::sin(azimuth), te = std::tan(elevation);
#pragma omp parallel for schedule(dynamic, 4)
  for (int iy = 0; iy < ny_; ++iy)
    for (int ix = 0; ix < nx_; ++ix) {
      const double x = x0_ + ix * cell_, y = y0_ + iy * cell_;
      if (b.room_at(x, y) < 0) continue;
      for (int iz = 0; iz < nz_; ++iz) {
        const Vec3 p{x, y, iz * zcell_};
        values_[(static_cast<size_t>(iz) * ny_ + iy) * nx_ + ix] = sun_reaches(b, p, dx, dy, te) ? 1.0f : 0.0f;
      }
    }
}

float SunMap::visibility(const Vec3& p) const {
  if (values_.empty()) return 0.0f;
  const double fx = (p.x - x0_) / cell_, fy = (p.y - y0_) / cell_, fz = p.z / zcell_;
  if (fx < 0 || fy < 0 || fz < 0 || fx >= nx_ - 1 || fy >= ny_ - 1 || fz >= nz_ - 1) return 0.0f;
  const int ix = static_cast<int>(fx), iy = static_cast<int>(fy), iz = static_cast<int>(fz);
  const float ax = static_cast<float>(fx - ix), ay = static_cast<float>(fy - iy), az = static_cast<float>(fz - iz);
  auto v = [&](int dx, int dy, int dz) {
    return values_[(static_cast<size_t>(iz + dz) * ny_ + (iy + dy)) * nx_ + (ix + dx)];
  };
  const float c00 = v(0, 0, 0) * (1 - ax) + v(1, 0, 0) * ax, c10 = v(0, 1, 0) * (1 - ax) + v(1, 1, 0) * ax;
  const float c01 = v(0, 0, 1) * (1 - ax) + v(1, 0, 1) * ax, c11 = v(0, 1, 1) * (1 - ax) + v(1, 1, 1) * ax;
  const float c0 = c00 * (1 - ay) + c10 * ay, c1 = c01 * (1 - ay) + c11 * ay;
  return c0 * (1 - az) + c1 * az;
}

}  // namespace omniloc::synth
