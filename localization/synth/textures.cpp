// Procedural materials of the synthetic building.
#include "localization/synth/textures.h"

#include <algorithm>
#include <cmath>

namespace omniloc::synth {

namespace {
uint64_t mix64(uint64_t x) {  // splitmix64's finaliser
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}
}  // namespace

uint64_t hash64(uint64_t a, uint64_t b, uint64_t c, uint64_t d) { return mix64(mix64(mix64(mix64(a) ^ b) ^ c) ^ d); }

namespace {
// The four lattice values around a cell, hash01(seed, i, j) = top 24 bits of mix(mix(mix(mix(seed) ^ i) ^ j) ^ 0).
struct NoiseCell {
  uint64_t seed = 0;
  int64_t ix = 0, iy = 0;
  float v00 = 0, v10 = 0, v01 = 0, v11 = 0;
  bool valid = false;
};
NoiseCell noise_cell(uint64_t seed, int64_t ix, int64_t iy) {
  // The corners share mix(seed) and, per column, mix(mix(seed) ^ i): 11 rounds instead of 16, same numbers.
  const uint64_t ms = mix64(seed);
  const uint64_t m0 = mix64(ms ^ static_cast<uint64_t>(ix)), m1 = mix64(ms ^ static_cast<uint64_t>(ix + 1));
  auto h = [](uint64_t mi, int64_t j) {
    return static_cast<float>(mix64(mix64(mi ^ static_cast<uint64_t>(j))) >> 40) * (1.0f / 16777216.0f);
  };
  return {seed, ix, iy, h(m0, iy), h(m1, iy), h(m0, iy + 1), h(m1, iy + 1), true};
}
}  // namespace

float value_noise(double x, double y, uint64_t seed) {
  const double fx = std::floor(x), fy = std::floor(y);
  const int64_t ix = static_cast<int64_t>(fx), iy = static_cast<int64_t>(fy);
  // Neighbouring pixels mostly fall in the same lattice cell, so each thread keeps the cells it computed last
  // (direct-mapped on the cell and seed): hashing was a fifth of the render's time.
  constexpr size_t kCacheSize = 256;
  thread_local NoiseCell cache[kCacheSize];
  const size_t slot = static_cast<size_t>((static_cast<uint64_t>(ix) * 0x9e3779b1ull) ^
                                          (static_cast<uint64_t>(iy) * 0x85ebca77ull) ^ (seed * 0xc2b2ae3dull)) >>
                          7 &
                      (kCacheSize - 1);
  NoiseCell& c = cache[slot];
  if (!c.valid || c.ix != ix || c.iy != iy || c.seed != seed) c = noise_cell(seed, ix, iy);
  auto smooth = [](double t) { return t * t * (3 - 2 * t); };
  const double ax = smooth(x - fx), ay = smooth(y - fy);
  const double a = c.v00 * (1 - ax) + c.v10 * ax;
  const double b = c.v01 * (1 - ax) + c.v11 * ax;
  return static_cast<float>(a * (1 - ay) + b * ay);
}

namespace {

Rgb scale(Rgb c, float s) { return {c.r * s, c.g * s, c.b * s}; }
Rgb mix(Rgb a, Rgb b, float t) { return {a.r + (b.r - a.r) * t, a.g + (b.g - a.g) * t, a.b + (b.b - a.b) * t}; }
Rgb palette(uint64_t h) {  // saturated poster / book colours
  const float hue = static_cast<float>(h % 360) / 60.0f;
  const float x = 1.0f - std::fabs(std::fmod(hue, 2.0f) - 1.0f);
  const float v = 0.45f + 0.45f * static_cast<float>((h >> 12) % 100) / 100.0f;
  Rgb c;
  switch (static_cast<int>(hue)) {
    case 0: c = {1, x, 0}; break;
    case 1: c = {x, 1, 0}; break;
    case 2: c = {0, 1, x}; break;
    case 3: c = {0, x, 1}; break;
    case 4: c = {x, 0, 1}; break;
    default: c = {1, 0, x}; break;
  }
  const float sat = 0.5f + 0.4f * static_cast<float>((h >> 24) % 100) / 100.0f;
  return scale(mix({1, 1, 1}, c, sat), v);
}
bool in(double v, double lo, double hi) { return v >= lo && v < hi; }

// Wall decoration in cells of 1.3 m along each wall face: what hangs there depends on the hash of (wall,
// face, cell), so the sequence of decorations along a wall is unique and tells the position.
Rgb wall_albedo(const RoomStyle& st, int room, int wall, int face, double u, double z, uint64_t seed) {
  const uint64_t wall_key = hash64(seed, static_cast<uint64_t>(wall), static_cast<uint64_t>(face));
  Rgb base = st.wall;
  if (st.wall_kind == WallKind::Tiles && z < 1.6) {
    const double t = 0.15;
    const double fu = u / t - std::floor(u / t), fz = z / t - std::floor(z / t);
    if (fu < 0.06 || fz < 0.06) return scale(st.trim, 1.3f);  // grout
    base = scale(base, 0.94f + 0.06f * hash01(wall_key, static_cast<uint64_t>(std::floor(u / t) + 1000),
                                               static_cast<uint64_t>(std::floor(z / t))));
  } else if (st.wall_kind == WallKind::Concrete) {
    base = scale(base, 0.85f + 0.2f * value_noise(u * 4, z * 4, wall_key));
    if (std::fmod(std::fabs(u), 1.2) < 0.02) return scale(base, 0.7f);  // formwork joints
  } else {
    base = scale(base, 0.95f + 0.05f * value_noise(u * 1.5, z * 1.5, wall_key));
  }
  if (z < 0.08) return st.trim;  // skirting board
  if (room == 3 && in(z, 0.95, 1.05)) return st.accent;  // the corridor's coloured band

  const double cell_w = 1.3;
  const double cell = std::floor(u / cell_w);
  const double lu = u - cell * cell_w;
  const uint64_t h = hash64(wall_key, static_cast<uint64_t>(static_cast<int64_t>(cell) + 100000));
  switch (h % 6) {
    case 0: case 1: {  // a poster: two-colour geometric print in a thin frame
      const double w = 0.5 + 0.3 * hash01(h, 1), ht = 0.6 + 0.3 * hash01(h, 2), u0 = 0.15 + 0.3 * hash01(h, 3);
      const double z0 = 1.1 + 0.2 * hash01(h, 4);
      if (in(lu, u0, u0 + w) && in(z, z0, z0 + ht)) {
        const double pu = (lu - u0) / w, pz = (z - z0) / ht;
        if (pu < 0.04 || pu > 0.96 || pz < 0.04 || pz > 0.96) return {0.1f, 0.1f, 0.1f};
        const Rgb c1 = palette(hash64(h, 5)), c2 = palette(hash64(h, 6));
        const int motif = static_cast<int>(hash64(h, 7) % 3);
        bool second;
        if (motif == 0) second = std::fmod(pu * 3 + pz * 2, 1.0) < 0.5;                       // diagonal bands
        else if (motif == 1) second = std::hypot(pu - 0.5, pz - 0.55) < 0.3;                 // a disc
        else second = (static_cast<int>(pu * 4) + static_cast<int>(pz * 5)) % 2 == 0;          // a checker
        return second ? c2 : c1;
      }
      break;
    }
    case 2: {  // a shelf of books
      if (in(z, 1.25, 1.95)) {
        const double board = std::fmod(z - 1.25, 0.35);
        if (board < 0.025) return scale(st.furniture, 0.8f);
        const double book_w = 0.035 + 0.02 * hash01(h, 9);
        const uint64_t book = static_cast<uint64_t>(std::floor(lu / book_w));
        if (board > 0.28 - 0.08 * hash01(h, book, 11)) return scale(base, 0.55f);  // shadow above the books
        return scale(palette(hash64(h, book, 10)), 0.75f);
      }
      break;
    }
    case 3: {  // a whiteboard with coloured scribbles
      const double u0 = 0.1, w = 1.1;
      if (in(lu, u0, u0 + w) && in(z, 1.0, 1.9)) {
        if (lu - u0 < 0.03 || u0 + w - lu < 0.03 || z - 1.0 < 0.03 || 1.9 - z < 0.03) return {0.6f, 0.6f, 0.62f};
        const double line = std::sin(lu * (9 + 6 * hash01(h, 12)) + 4 * hash01(h, 13)) * 0.08;
        const double row = std::fmod(z - 1.05 + line, 0.16);
        if (row < 0.018 && hash01(h, static_cast<uint64_t>((z - 1.0) / 0.16), 14) < 0.7)
          return palette(hash64(h, static_cast<uint64_t>((z - 1.0) / 0.16), 15));
        return {0.93f, 0.93f, 0.95f};
      }
      break;
    }
    case 4: {  // a notice strip: vertical stripes whose widths and colours vary
      if (in(z, 0.7, 1.0)) {
        const double sw = 0.06 + 0.1 * hash01(h, 16);
        return palette(hash64(h, static_cast<uint64_t>(std::floor(lu / sw)), 17));
      }
      break;
    }
    default: break;  // bare wall
  }
  return base;
}

Rgb floor_albedo(const RoomStyle& st, double x, double y, uint64_t seed) {
  const double t = st.floor_tile_m;
  switch (st.floor_kind) {
    case FloorKind::Tiles: {
      const double fu = x / t - std::floor(x / t), fv = y / t - std::floor(y / t);
      if (fu < 0.04 || fv < 0.04) return scale(st.floor_alt, 0.6f);
      const bool odd = (static_cast<int64_t>(std::floor(x / t)) + static_cast<int64_t>(std::floor(y / t))) % 2;
      return odd ? st.floor_alt : st.floor;
    }
    case FloorKind::Parquet: {
      const int64_t plank = static_cast<int64_t>(std::floor(y / t));
      const double grain = value_noise(x * 3 + plank * 7.1, y * 40, seed);
      return scale(mix(st.floor, st.floor_alt, hash01(seed, static_cast<uint64_t>(plank))), 0.85f + 0.3f * static_cast<float>(grain));
    }
    case FloorKind::Linoleum: {
      const bool strip = std::fmod(std::fabs(x), t) < 0.04;
      return scale(strip ? st.floor_alt : st.floor, 0.9f + 0.2f * value_noise(x * 2, y * 2, seed));
    }
    case FloorKind::Concrete:
      return scale(st.floor, 0.8f + 0.35f * value_noise(x * 3, y * 3, seed));
    case FloorKind::Carpet:
    default:
      return scale(mix(st.floor, st.floor_alt, value_noise(x * 2.5, y * 2.5, seed)),
                   0.9f + 0.2f * value_noise(x * 9, y * 9, seed + 1));
  }
}

Rgb box_albedo(const Box& box, const SurfacePoint& s, uint64_t seed) {
  const double z = s.p.z;
  Rgb c = box.color;
  switch (box.kind) {
    case FurnitureKind::Cabinet:
    case FurnitureKind::Fridge:
      if (s.kind == SurfaceKind::BoxSide && std::fmod(s.u + 10, 0.5) < 0.02) return scale(c, 0.55f);  // doors
      if (s.kind == SurfaceKind::BoxSide && std::fabs(z - box.height * 0.55) < 0.03) return {0.2f, 0.2f, 0.2f};
      break;
    case FurnitureKind::Desk:
      if (s.kind == SurfaceKind::BoxSide && z < box.height - 0.05) return scale(c, 0.45f);  // the dark knee space
      break;
    case FurnitureKind::Shelf:
      if (s.kind == SurfaceKind::BoxSide && std::fmod(z, 0.4) > 0.03) {
        const uint64_t book = static_cast<uint64_t>(std::floor((s.u + 10) / 0.04));
        return scale(palette(hash64(seed, book, static_cast<uint64_t>(z / 0.4), 21)), 0.7f);
      }
      break;
    case FurnitureKind::Printer:
      if (s.kind == SurfaceKind::BoxSide && std::fabs(z - box.height * 0.7) < 0.05) return {0.15f, 0.15f, 0.18f};
      break;
    case FurnitureKind::Stair:
      if (s.kind == SurfaceKind::BoxSide) return scale(c, 0.7f);
      if (std::fmod(s.p.y + 10, 0.36) < 0.03) return {0.8f, 0.7f, 0.1f};  // the yellow step nosing
      break;
    case FurnitureKind::Plant:
      return scale(c, 0.6f + 0.6f * value_noise(s.u * 12, z * 12, seed));
    default: break;
  }
  return scale(c, s.kind == SurfaceKind::BoxTop ? 1.05f : 0.95f);
}

}  // namespace

Material material_at(const Building& b, const SurfacePoint& s, uint64_t seed) {
  const RoomStyle& st = b.rooms[static_cast<size_t>(s.room)].style;
  Material m;
  switch (s.kind) {
    case SurfaceKind::Wall: {
      const Wall& w = b.walls[static_cast<size_t>(s.index)];
      if (w.outer) {
        for (const auto& win : w.windows) {
          if (s.u >= win.u0 - 0.05 && s.u <= win.u1 + 0.05 && s.p.z >= win.z0 - 0.05 && s.p.z <= win.z1 + 0.05) {
            const bool glass = s.u > win.u0 && s.u < win.u1 && s.p.z > win.z0 && s.p.z < win.z1 &&
                               std::fabs(s.u - (win.u0 + win.u1) / 2) > 0.025;  // the central mullion
            if (glass) {
              m.window = true;
              m.albedo = {1, 1, 1};
            } else {
              m.albedo = {0.85f, 0.85f, 0.85f};  // the frame
            }
            return m;
          }
        }
      }
      if (w.z0 > 0.5 && s.p.z < w.z0 + 0.06) {  // the lintel's door frame
        m.albedo = {0.35f, 0.25f, 0.18f};
        return m;
      }
      m.albedo = wall_albedo(st, s.room, s.index, s.face, s.u, s.p.z, seed);
      return m;
    }
    case SurfaceKind::Floor:
      m.albedo = floor_albedo(st, s.p.x, s.p.y, hash64(seed, static_cast<uint64_t>(s.room), 31));
      return m;
    case SurfaceKind::Ceiling: {
      for (const auto& lamp : b.lamps) {
        if (std::fabs(s.p.x - lamp.position.x) < 0.6 && std::fabs(s.p.y - lamp.position.y) < 0.15) {
          m.lamp_fixture = true;
          m.albedo = {0.95f, 0.95f, 0.95f};
          return m;
        }
      }
      const double fx = std::fmod(std::fabs(s.p.x) + 0.3, 0.6), fy = std::fmod(std::fabs(s.p.y) + 0.3, 0.6);
      m.albedo = (fx < 0.02 || fy < 0.02) ? scale(st.ceiling, 0.8f) : st.ceiling;  // suspended ceiling panels
      return m;
    }
    case SurfaceKind::BoxSide:
    case SurfaceKind::BoxTop:
      m.albedo = box_albedo(b.boxes[static_cast<size_t>(s.index)], s, hash64(seed, static_cast<uint64_t>(s.index)));
      return m;
  }
  return m;
}

}  // namespace omniloc::synth
