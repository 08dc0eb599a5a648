// Ray casting, shading and the omnidirectional camera.
#include "localization/synth/render.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "localization/synth/ray.h"
#include "localization/synth/textures.h"

namespace omniloc::synth {

namespace {
constexpr double kPi = std::numbers::pi;
double deg(double d) { return d * kPi / 180.0; }
}  // namespace

double column_azimuth(const PanoramaCamera& camera, double column_center, double heading) {
  return heading + kPi - 2 * kPi * column_center / camera.width;
}

Renderer::Renderer(const Building& building, const LightingModel& lighting, const PanoramaCamera& camera,
                   uint64_t seed)
    : building_(building), lighting_(lighting), camera_(camera), seed_(seed) {
  if (lighting_.sun_power > 0) sun_ = SunMap(building_, lighting_.sun_azimuth, lighting_.sun_elevation);
  const double ce = std::cos(lighting_.sun_elevation);
  to_sun_ = {std::cos(lighting_.sun_azimuth) * ce, std::sin(lighting_.sun_azimuth) * ce, std::sin(lighting_.sun_elevation)};
  windows_by_room_.resize(building_.rooms.size());
  lamps_by_room_.resize(building_.rooms.size());
  for (const auto& l : building_.lamps)
    if (l.room >= 0 && l.room < static_cast<int>(lamps_by_room_.size()))
      lamps_by_room_[static_cast<size_t>(l.room)].push_back(l.position);
  for (const auto& w : building_.walls) {
    const double ex = w.b.x - w.a.x, ey = w.b.y - w.a.y, len = std::hypot(ex, ey);
    wall_frames_.push_back({ex, ey, len});
    if (!w.outer) continue;
    for (const auto& win : w.windows) {
      const double um = (win.u0 + win.u1) / 2;
      Vec3 c{w.a.x + ex * um / len, w.a.y + ey * um / len, (win.z0 + win.z1) / 2};
      // Inward normal: the side where the building is.
      Vec3 n{-ey / len, ex / len, 0};
      if (building_.room_at(c.x + n.x * 0.1, c.y + n.y * 0.1) < 0) n = {-n.x, -n.y, 0};
      const int room = building_.room_at(c.x + n.x * 0.1, c.y + n.y * 0.1);
      if (room >= 0) windows_by_room_[static_cast<size_t>(room)].push_back({c, n, (win.u1 - win.u0) * (win.z1 - win.z0), room});
    }
  }
}

Rgb Renderer::shade(const SurfacePoint& s) const {
  const Material m = material_at(building_, s, seed_);
  const LightingModel& L = lighting_;
  if (m.window) {
    // The view outside: sky by day (a little brighter towards the top), night outside.
    const float top = static_cast<float>(0.9 + 0.1 * (s.p.z - 0.9) / 1.3);
    return {L.window_emission.r * top, L.window_emission.g * top, L.window_emission.b * top};
  }
  // Ambient, a little different per face orientation so edges stay visible in flat light.
  double face = 1.0;
  if (s.kind == SurfaceKind::Wall || s.kind == SurfaceKind::BoxSide)
    face = 0.9 + 0.08 * (0.6 * s.normal.x + 0.8 * s.normal.y);
  else if (s.kind == SurfaceKind::Ceiling)
    face = 0.85;
  double light = L.ambient * face;
  // Daylight through the windows of the point's room, falling off with distance.
  if (L.window_glow > 0) {
    double glow = 0;
    for (const auto& w : windows_by_room_[static_cast<size_t>(s.room)]) {
      const double vx = s.p.x - w.center.x, vy = s.p.y - w.center.y, vz = s.p.z - w.center.z;
      // area x cos_out x (0.3 + 0.7 cos_in) / (1 + d^2) with cos = dot / d, written with one division (the
      // divisions were most of the shading time); nothing from behind the window's plane.
      const double out_dot = vx * w.inward.x + vy * w.inward.y;
      if (out_dot <= 0) continue;
      const double d2 = vx * vx + vy * vy + vz * vz, d = std::sqrt(d2) + 1e-6;
      const double in_dot = std::max(0.0, -(vx * s.normal.x + vy * s.normal.y + vz * s.normal.z));
      glow += w.area * out_dot * (0.3 * d + 0.7 * in_dot) / (d * d * (1.0 + d2));
    }
    light += L.window_glow * glow;
  }
  Rgb lamp{0, 0, 0};
  if (L.lamp_power > 0) {
    if (m.lamp_fixture) return {1.6f * L.lamp_color.r, 1.6f * L.lamp_color.g, 1.6f * L.lamp_color.b};
    double sum = 0;
    for (const Vec2& l : lamps_by_room_[static_cast<size_t>(s.room)]) {
      const double vx = l.x - s.p.x, vy = l.y - s.p.y, vz = building_.ceiling_height - s.p.z;
      // cos_surface x (0.25 + 0.75 cos_down) / (0.6 + 0.15 d^2), one division (as the window glow above).
      const double surface_dot = vx * s.normal.x + vy * s.normal.y + vz * s.normal.z;
      if (surface_dot <= 0) continue;
      const double d2 = vx * vx + vy * vy + vz * vz, d = std::sqrt(d2) + 1e-6;
      const double down_dot = std::max(0.0, vz);  // the fixture shines downwards
      sum += surface_dot * (0.25 * d + 0.75 * down_dot) / (d * d * (0.6 + 0.15 * d2));
    }
    const float k = static_cast<float>(L.lamp_power * sum);
    lamp = {k * L.lamp_color.r, k * L.lamp_color.g, k * L.lamp_color.b};
  }
  double sun = 0;
  if (L.sun_power > 0 && !sun_.empty()) {
    const double cos_s = to_sun_.x * s.normal.x + to_sun_.y * s.normal.y + to_sun_.z * s.normal.z;
    if (cos_s > 0) {
      const Vec3 q{s.p.x + s.normal.x * 0.03, s.p.y + s.normal.y * 0.03, s.p.z + s.normal.z * 0.03};
      sun = L.sun_power * cos_s * sun_.visibility(q);
    }
  }
  const float base = static_cast<float>(light + sun);
  return {m.albedo.r * (base + lamp.r), m.albedo.g * (base + lamp.g), m.albedo.b * (base + lamp.b)};
}

Image Renderer::render(double x, double y, double heading) const {
  const int W = camera_.width, H = camera_.height;
  const double h = camera_.eye_height, ceil_h = building_.ceiling_height;
  const int cam_room = std::max(0, building_.room_at(x, y));
  std::vector<float> radiance(static_cast<size_t>(W) * H * 3);

  struct Crossing {
    double t, t_out, u;
    int index, axis;
    bool box;
  };
  std::vector<Crossing> crossings;
  std::vector<double> slopes(static_cast<size_t>(H));
  for (int r = 0; r < H; ++r) {
    const double e = camera_.elevation_top_deg +
                     (camera_.elevation_bottom_deg - camera_.elevation_top_deg) * (r + 0.5) / H;
    slopes[static_cast<size_t>(r)] = std::tan(deg(e));
  }

  for (int c = 0; c < W; ++c) {
    const double az = column_azimuth(camera_, c + 0.5, heading);
    const double dx = std::cos(az), dy = std::sin(az);
    crossings.clear();
    for (size_t i = 0; i < building_.walls.size(); ++i) {
      double t, u;
      if (ray_segment(x, y, dx, dy, building_.walls[i].a, building_.walls[i].b, &t, &u))
        crossings.push_back({t, t, u, static_cast<int>(i), 0, false});
    }
    for (size_t i = 0; i < building_.boxes.size(); ++i) {
      double t0, t1;
      int axis;
      if (ray_rect(x, y, dx, dy, building_.boxes[i].rect, &t0, &t1, &axis))
        crossings.push_back({t0, t1, 0, static_cast<int>(i), axis, true});
    }
    std::sort(crossings.begin(), crossings.end(), [](const Crossing& a, const Crossing& b) { return a.t < b.t; });

    for (int r = 0; r < H; ++r) {
      const double s = slopes[static_cast<size_t>(r)];
      SurfacePoint sp;
      bool hit = false;
      auto at = [&](double d) { return Vec3{x + dx * d, y + dy * d, h + s * d}; };
      auto floor_or_ceiling = [&](double limit) {
        if (s < 0 && -h / s < limit) {
          const double d = -h / s;
          sp = {SurfaceKind::Floor, {x + dx * d, y + dy * d, 0}, {0, 0, 1}, 0, 0, 0, 0};
          return true;
        }
        if (s > 0 && (ceil_h - h) / s < limit) {
          const double d = (ceil_h - h) / s;
          sp = {SurfaceKind::Ceiling, {x + dx * d, y + dy * d, ceil_h}, {0, 0, -1}, 0, 0, 0, 0};
          return true;
        }
        return false;
      };
      for (const auto& cr : crossings) {
        if (floor_or_ceiling(cr.t)) {
          hit = true;
          break;
        }
        const double z = h + s * cr.t;
        if (!cr.box) {
          const Wall& w = building_.walls[static_cast<size_t>(cr.index)];
          if (z < w.z0 || z > w.z1) continue;  // under a lintel: through the doorway
          const WallFrame& f = wall_frames_[static_cast<size_t>(cr.index)];
          Vec3 n{-f.ey / f.len, f.ex / f.len, 0};
          int face = 0;
          if (n.x * dx + n.y * dy > 0) {
            n = {-n.x, -n.y, 0};
            face = 1;
          }
          sp = {SurfaceKind::Wall, at(cr.t), n, 0, cr.index, face, cr.u};
          hit = true;
          break;
        }
        const Box& b = building_.boxes[static_cast<size_t>(cr.index)];
        if (z <= b.height) {
          const Vec3 p = at(cr.t);
          const Vec3 n = cr.axis == 0 ? Vec3{dx > 0 ? -1.0 : 1.0, 0, 0} : Vec3{0, dy > 0 ? -1.0 : 1.0, 0};
          sp = {SurfaceKind::BoxSide, p, n, 0, cr.index, cr.axis, cr.axis == 0 ? p.y : p.x};
          hit = true;
          break;
        }
        if (s < 0) {
          const double d_top = (b.height - h) / s;
          if (d_top < cr.t_out) {
            const Vec3 p{x + dx * d_top, y + dy * d_top, b.height};
            sp = {SurfaceKind::BoxTop, p, {0, 0, 1}, 0, cr.index, 2, p.x};
            hit = true;
            break;
          }
        }
      }
      if (!hit && !floor_or_ceiling(1e9)) {  // nothing at all (outside the plan): black
        continue;
      }
      // The style is the room the surface stands in: step back towards the camera off walls.
      const int room = building_.room_at(sp.p.x - dx * 0.02, sp.p.y - dy * 0.02);
      sp.room = room >= 0 ? room : cam_room;
      const Rgb v = shade(sp);
      float* out = &radiance[(static_cast<size_t>(r) * W + c) * 3];
      out[0] = v.r;
      out[1] = v.g;
      out[2] = v.b;
    }
  }

  // Camera response: auto-exposure on the mean (a square-root response, so bright windows darken the room as
  // a real camera's does), bloom of the over-exposed parts, saturation, clipping.
  double mean = 0;
  for (float v : radiance) mean += v;
  mean /= static_cast<double>(radiance.size());
  const float gain =
      static_cast<float>(lighting_.exposure * std::clamp(std::sqrt(0.45 / std::max(mean, 1e-3)), 0.6, 2.2));
  for (float& v : radiance) v *= gain;
  if (lighting_.bloom > 0) {
    // Separable box blur (radius 5, twice) of what exceeds white, added back: glare around windows and patches.
    std::vector<float> over(radiance.size()), tmp(radiance.size());
    for (size_t i = 0; i < radiance.size(); ++i) over[i] = std::max(0.0f, radiance[i] - 1.0f);
    // Sliding-window sums: horizontal (wrapping round, the panorama is a full circle), then vertical.
    const int R = 5;
    const float norm = 1.0f / (2 * R + 1);
    std::vector<int> wrapped(static_cast<size_t>(W + 2 * R + 2));  // column c (from -R to W + R) round the circle
    for (int c = -R; c <= W + R + 1; ++c) wrapped[static_cast<size_t>(c + R)] = (c % W + W) % W;
    for (int pass = 0; pass < 2; ++pass) {
      for (int r = 0; r < H; ++r)
        for (int ch = 0; ch < 3; ++ch) {
          auto src = [&](int c) {
            return over[(static_cast<size_t>(r) * W + wrapped[static_cast<size_t>(c + R)]) * 3 + ch];
          };
          float acc = 0;
          for (int k = -R; k <= R; ++k) acc += src(k);
          for (int c = 0; c < W; ++c) {
            tmp[(static_cast<size_t>(r) * W + c) * 3 + ch] = acc * norm;
            acc += src(c + R + 1) - src(c - R);
          }
        }
      // Vertical: one running sum per (column, channel), the rows walked in memory order (a column-wise walk
      // missed the cache on every row); the same additions per column in the same order as a column loop.
      const size_t row_len = static_cast<size_t>(W) * 3;
      auto row_of = [&](int r) { return &tmp[static_cast<size_t>(std::clamp(r, 0, H - 1)) * row_len]; };
      std::vector<float> acc(row_len, 0.0f);
      for (int k = -R; k <= R; ++k) {
        const float* src = row_of(k);
        for (size_t j = 0; j < row_len; ++j) acc[j] += src[j];
      }
      for (int r = 0; r < H; ++r) {
        float* dst = &over[static_cast<size_t>(r) * row_len];
        const float *in = row_of(r + R + 1), *out = row_of(r - R);
        for (size_t j = 0; j < row_len; ++j) {
          dst[j] = acc[j] * norm;
          acc[j] += in[j] - out[j];
        }
      }
    }
    for (size_t i = 0; i < radiance.size(); ++i) radiance[i] += lighting_.bloom * over[i] * 3.0f;
  }
  Image img = Image::blank(W, H, 3);
  for (size_t p = 0; p < static_cast<size_t>(W) * H; ++p) {
    float* v = &radiance[p * 3];
    if (lighting_.saturation != 1.0f) {
      const float lum = 0.299f * v[0] + 0.587f * v[1] + 0.114f * v[2];
      for (int ch = 0; ch < 3; ++ch) v[ch] = lum + lighting_.saturation * (v[ch] - lum);
    }
    for (int ch = 0; ch < 3; ++ch)
      img.pixels[p * 3 + ch] = static_cast<uint8_t>(std::clamp(v[ch], 0.0f, 1.0f) * 255.0f + 0.5f);
  }
  return img;
}

OmniCameraGeometry geometry_of(const OmniCamera& c, int panorama_width) {
  OmniCameraGeometry g;
  g.center_x = c.center_x;
  g.center_y = c.center_y;
  g.inner_radius = c.inner_radius;
  g.outer_radius = c.outer_radius;
  g.image_width = c.width;
  g.image_height = c.height;
  // imaging's UnwrapParams aim column u's centre at first + 360 u / width; ours puts column 0's left edge at
  // first_column_deg, so its centre lies half a column further on.
  g.first_column_deg = c.first_column_deg + 180.0 / panorama_width;
  g.clockwise = true;
  g.outer_radius_at_top = true;
  return g;
}

OmniProjector::OmniProjector(const OmniCamera& cam, int pano_w, int pano_h)
    : camera_(cam), pano_w_(pano_w), pano_h_(pano_h) {
  const size_t n = static_cast<size_t>(cam.width) * cam.height;
  tap_index_.assign(n, -1);
  rim_.assign(n, 1.0f);
  background_.assign(n * 3, 10);
  const double two_pi = 2 * kPi, first = deg(cam.first_column_deg);
  // The camera's reflection covers the mirror's centre out to the inner radius, where the usable panorama
  // starts (the panorama's bottom row is drawn from there on, as unwrap samples it).
  const double blob_r = cam.inner_radius;
  const int W = pano_w, H = pano_h;
  for (int py = 0; py < cam.height; ++py) {
    for (int px = 0; px < cam.width; ++px) {
      const size_t idx = static_cast<size_t>(py) * cam.width + px;
      const double vx = px - cam.center_x, vy = py - cam.center_y;  // pixel centres at integers, as imaging/unwrap.h
      const double r = std::hypot(vx, vy);
      if (r > cam.outer_radius + 1.0) continue;  // outside the mirror: the dark housing
      if (r < blob_r) {
        // The camera's own reflection: a dark grey disc with a lighter rim.
        const double rim = std::max(0.0, 1.0 - std::fabs(r - blob_r * 0.8) / 4.0);
        background_[idx * 3 + 0] = background_[idx * 3 + 1] = static_cast<uint8_t>(38 + 40 * rim);
        background_[idx * 3 + 2] = static_cast<uint8_t>(42 + 40 * rim);
        tap_index_[idx] = -2;
        continue;
      }
      // Panorama coordinates of this pixel (continuous, pixel centres at +0.5), columns wrapping round.
      double ang = std::atan2(vy, vx) - first;
      ang -= two_pi * std::floor(ang / two_pi);
      const double col = ang / two_pi * W - 0.5;
      const double row =
          std::clamp((cam.outer_radius - r) / (cam.outer_radius - cam.inner_radius) * H, 0.0, static_cast<double>(H)) -
          0.5;
      const double fc = std::floor(col), fr = std::floor(row);
      const float ac = static_cast<float>(col - fc), ar = static_cast<float>(row - fr);
      const int c0 = ((static_cast<int>(fc) % W) + W) % W, c1 = (c0 + 1) % W;
      const int r0 = std::clamp(static_cast<int>(fr), 0, H - 1), r1 = std::clamp(static_cast<int>(fr) + 1, 0, H - 1);
      auto off = [&](int c, int rr) { return static_cast<uint32_t>((rr * W + c) * 3); };
      taps_.push_back({off(c0, r0), off(c1, r0), off(c0, r1), off(c1, r1), (1 - ac) * (1 - ar), ac * (1 - ar),
                       (1 - ac) * ar, ac * ar});
      tap_index_[idx] = static_cast<int32_t>(taps_.size() - 1);
      // The mirror's rim darkens the last pixel (vignetting).
      if (r > cam.outer_radius) rim_[idx] = static_cast<float>(cam.outer_radius + 1.0 - r);
    }
  }
}

Image OmniProjector::project(const Image& pano, uint64_t noise_seed, float noise_sigma) const {
  if (pano.width != pano_w_ || pano.height != pano_h_ || pano.channels != 3)
    throw std::invalid_argument("OmniProjector: panorama is " + std::to_string(pano.width) + "x" +
                                std::to_string(pano.height) + ", expected " + std::to_string(pano_w_) + "x" +
                                std::to_string(pano_h_) + " RGB");
  Image omni = Image::blank(camera_.width, camera_.height, 3);
  const uint8_t* src = pano.pixels.data();
  const size_t n = static_cast<size_t>(camera_.width) * camera_.height;
  // Sensor noise: a sum of two uniforms (triangular, standard deviation noise_sigma), from a xorshift stream
  // seeded per frame, so frames are reproducible. Drawn first in its own loop (the stream is serial; the
  // pixel loop below then has no dependency from one pixel to the next).
  std::vector<float> noise(n);
  uint64_t state = hash64(noise_seed, 0x0e11);
  for (size_t i = 0; i < n; ++i) {
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    noise[i] = ((static_cast<float>(state & 0xffff) + static_cast<float>((state >> 16) & 0xffff)) / 65536.0f - 1.0f) *
               noise_sigma * 2.449f;
  }
  auto store = [](uint8_t* out, const float* rgb, float nz) {
    for (int ch = 0; ch < 3; ++ch) out[ch] = static_cast<uint8_t>(std::clamp(rgb[ch] + nz, 0.0f, 255.0f) + 0.5f);
  };
  for (size_t i = 0; i < n; ++i) {
    float rgb[3];
    const int32_t t = tap_index_[i];
    if (t < 0) {
      for (int ch = 0; ch < 3; ++ch) rgb[ch] = background_[i * 3 + ch];
    } else {
      const Tap& tp = taps_[static_cast<size_t>(t)];
      for (int ch = 0; ch < 3; ++ch)
        rgb[ch] = tp.w00 * src[tp.i00 + ch] + tp.w01 * src[tp.i01 + ch] + tp.w10 * src[tp.i10 + ch] +
                  tp.w11 * src[tp.i11 + ch];
      if (rim_[i] < 1.0f)
        for (float& v : rgb) v = 10.0f + (v - 10.0f) * rim_[i];
    }
    store(&omni.pixels[i * 3], rgb, noise[i]);
  }
  return omni;
}

Image panorama_to_omni(const Image& panorama, const OmniCamera& camera, uint64_t noise_seed, float noise_sigma) {
  return OmniProjector(camera, panorama.width, panorama.height).project(panorama, noise_seed, noise_sigma);
}

}  // namespace omniloc::synth
