// The three lighting conditions of COLD's sequences, as models a renderer can evaluate per surface point.
//
//  cloudy: diffuse daylight. An even ambient term, a little brighter near windows (soft sky light falling off
//          with the distance to the window), windows bright grey-white. Lamps off.
//  night:  each room's ceiling lamps on: warm white light with an inverse-square-like falloff and a Lambert
//          cosine, the lamp fixtures themselves glowing, and the light they bounce off walls and ceiling (a
//          strong ambient), so rooms are well lit but dimmer than by day; windows dark grey (the night outside
//          and the room mirrored in the glass); more sensor noise (the camera's gain is up).
//  sunny:  strong direct sun through the windows: a sun direction (azimuth, elevation) and a precomputed
//          visibility grid (SunMap: a ray from each voxel towards the sun, blocked by walls and furniture and
//          passed only through window openings and doorways), giving bright patches on floors, walls and
//          furniture with hard shadows. Bright sky light near every window, windows glare (values above white,
//          spread by a wide bloom), the camera over-exposes and the sensor's saturation loses colour.
#pragma once

#include <cstdint>
#include <vector>

#include "localization/cold_sequence.h"
#include "localization/synth/building.h"

namespace omniloc::synth {

struct LightingModel {
  Condition condition = Condition::Cloudy;
  float ambient = 1.0f;           // multiplies albedo everywhere
  float window_glow = 0.35f;      // extra diffuse light near windows (daylight)
  Rgb window_emission{1.0f, 1.0f, 1.0f};
  float lamp_power = 0.0f;        // night: lamp intensity at 1 m
  Rgb lamp_color{1.0f, 0.85f, 0.62f};
  float sun_power = 0.0f;         // sunny: direct sun irradiance (in albedo units; >1 saturates)
  double sun_azimuth = 0, sun_elevation = 0;  // radians; direction towards the sun
  float exposure = 1.0f;          // camera gain before clipping
  float saturation = 1.0f;        // 1 = unchanged colours, < 1 = washed out
  float bloom = 0.0f;             // share of over-exposure spread to neighbouring pixels
  float noise_sigma = 1.0f;       // sensor noise, 8-bit levels
};

LightingModel lighting_for(Condition c);

// Which points see the sun: a voxel grid over the building (5 cm in plan, 10 cm in height) holding 1 when the
// ray from the voxel centre towards the sun leaves the building through a window opening unobstructed.
class SunMap {
 public:
  SunMap() = default;
  SunMap(const Building& building, double azimuth, double elevation);
  // Trilinear lookup in [0, 1]; 0 outside the grid.
  float visibility(const Vec3& p) const;
  bool empty() const { return values_.empty(); }

 private:
  double x0_ = 0, y0_ = 0, cell_ = 0.05, zcell_ = 0.1;
  int nx_ = 0, ny_ = 0, nz_ = 0;
  std::vector<float> values_;
};

// True if the ray from p towards (dx, dy, tan_elevation) (horizontal unit direction) escapes through a window.
bool sun_reaches(const Building& building, const Vec3& p, double dx, double dy, double tan_elevation);

}  // namespace omniloc::synth
