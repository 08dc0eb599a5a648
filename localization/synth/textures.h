// Procedural materials: per-room paint, floors and furniture colours (what makes rooms learnable) and fine,
// position-dependent detail (posters, shelves of books, whiteboards, notice strips, tiles, wood grain) hashed
// from where on which wall a point lies, so that the position within a room is recoverable from a panorama.
#pragma once

#include <cstdint>

#include "localization/synth/building.h"

namespace omniloc::synth {

enum class SurfaceKind { Wall, Floor, Ceiling, BoxSide, BoxTop };

struct SurfacePoint {
  SurfaceKind kind = SurfaceKind::Wall;
  Vec3 p;         // world position
  Vec3 normal;    // facing the viewer
  int room = 0;   // the room the point lies in (its style)
  int index = 0;  // wall or box index
  int face = 0;   // which side of a wall (0/1), or a box's entry axis
  double u = 0;   // metres along the wall / box face
};

struct Material {
  Rgb albedo;
  bool window = false;        // shows the outside: the lighting's window emission times albedo (frame = dark)
  bool lamp_fixture = false;  // a ceiling lamp's diffuser: glows when the lamps are on
};

// `seed` varies the details (which posters where, their colours), never the plan.
Material material_at(const Building& building, const SurfacePoint& s, uint64_t seed);

// Deterministic hashing and value noise, shared by the textures and the sensor noise.
uint64_t hash64(uint64_t a, uint64_t b = 0, uint64_t c = 0, uint64_t d = 0);
inline float hash01(uint64_t a, uint64_t b = 0, uint64_t c = 0, uint64_t d = 0) {
  return static_cast<float>(hash64(a, b, c, d) >> 40) * (1.0f / 16777216.0f);
}
float value_noise(double x, double y, uint64_t seed);  // smooth, in [0, 1], unit lattice

}  // namespace omniloc::synth
