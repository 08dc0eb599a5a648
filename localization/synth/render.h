// Ray casting the synthetic building into panoramas, and the catadioptric camera that sees them as an annulus.
//
// Panorama geometry: column c looks at the azimuth heading + pi - 2 pi (c + 0.5) / width, so the middle
// column looks straight ahead and columns advance clockwise seen from above (towards the robot's right), as a
// forward camera's image does; row r looks at an elevation spaced evenly from elevation_top (row 0) to
// elevation_bottom. For each column one 2D ray finds every wall and furniture footprint it crosses; each row
// then walks that list with its own slope to find the wall, furniture face, floor or ceiling it meets.
#pragma once

#include <cstdint>

#include "imaging/image.h"
#include "localization/cold_sequence.h"
#include "localization/synth/building.h"
#include "localization/synth/lighting.h"

namespace omniloc::synth {

struct PanoramaCamera {
  int width = 512, height = 128;
  double eye_height = 1.0;  // metres above the floor
  double elevation_top_deg = 40, elevation_bottom_deg = -50;
};

double column_azimuth(const PanoramaCamera& camera, double column_center, double heading);

class Renderer {
 public:
  // Builds the sun's visibility grid when the lighting has a sun (a second or so, once per sequence).
  Renderer(const Building& building, const LightingModel& lighting, const PanoramaCamera& camera, uint64_t seed);
  // The panorama seen from (x, y) looking along `heading` (radians): 8-bit RGB, width x height.
  Image render(double x, double y, double heading) const;
  const PanoramaCamera& camera() const { return camera_; }
  const LightingModel& lighting() const { return lighting_; }

 private:
  struct WindowLight {
    Vec3 center, inward;
    double area;
    int room;
  };
  struct WallFrame {
    double ex, ey, len;  // the segment's direction and length
  };
  Rgb shade(const struct SurfacePoint& s) const;

  const Building& building_;
  LightingModel lighting_;
  PanoramaCamera camera_;
  uint64_t seed_;
  SunMap sun_;
  Vec3 to_sun_;  // unit vector towards the sun
  // Per room, in the building's order: only a point's own room's windows and lamps light it, so shading
  // walks these short lists instead of every window and lamp (the same sums in the same order).
  std::vector<std::vector<WindowLight>> windows_by_room_;
  std::vector<std::vector<Vec2>> lamps_by_room_;
  std::vector<WallFrame> wall_frames_;  // per wall, for the hit's normal without a hypot per pixel
};

// The catadioptric image: the panorama mapped into the annulus between the inner and outer radius (row 0 at
// the outer radius), column 0's left edge at image angle first_column_deg (atan2(y - cy, x - cx) in image
// coordinates, y down, pixel centres at integer coordinates as imaging/unwrap.h has them) and columns
// advancing with increasing image angle (clockwise on screen); black
// outside the mirror, a dark central blob (the camera's own reflection) inside the inner radius, sensor noise.
struct OmniCamera {
  int width = 480, height = 480;
  double center_x = 242.4, center_y = 238.7;  // deliberately off the image centre, as a real mirror is
  double inner_radius = 50, outer_radius = 226;
  double first_column_deg = 90;  // so the middle column (straight ahead) points up in the image
};

// In imaging/unwrap.h's conventions (pixel centres at integer coordinates, column centres).
OmniCameraGeometry geometry_of(const OmniCamera& camera, int panorama_width);

// The panorama-to-omni mapping, precomputed once (per pixel: which panorama pixels, which bilinear weights).
class OmniProjector {
 public:
  OmniProjector(const OmniCamera& camera, int panorama_width, int panorama_height);
  Image project(const Image& panorama, uint64_t noise_seed, float noise_sigma) const;

 private:
  struct Tap {
    uint32_t i00, i01, i10, i11;  // pixel offsets into the panorama (row-major, times 3)
    float w00, w01, w10, w11;
  };
  OmniCamera camera_;
  int pano_w_, pano_h_;
  std::vector<int32_t> tap_index_;  // per omni pixel: index into taps_, or -1 (housing) / -2 (central blob)
  std::vector<float> rim_;          // per omni pixel: 1 inside the mirror, fading to 0 over its last pixel
  std::vector<Tap> taps_;
  std::vector<uint8_t> background_;  // the housing and the blob, noise-free
};
Image panorama_to_omni(const Image& panorama, const OmniCamera& camera, uint64_t noise_seed, float noise_sigma);

}  // namespace omniloc::synth
