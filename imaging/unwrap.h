// Omnidirectional (catadioptric) image -> panorama unwrapping, and an automatic estimate of the mirror circle.
//
//   UnwrapParams p = estimate_mirror_circle(omni).params(512, 128);   // or fill centre and radii by hand
//   UnwrapMap map(p, omni.width, omni.height);                         // precomputed once per camera
//   Image pano = map.apply(omni);                                      // fast for every further image
//
// Coordinates: pixel (i, j) of the omni image has its centre at (x, y) = (i, j), x to the right, y down
// (OpenCV's remap convention). Panorama column u looks in direction
//   theta(u) = first_column_deg + 360 * u / width            (degrees),
// measured from the omni image's +x axis, turning counterclockwise on screen (towards -y) unless `clockwise`.
// Row v samples radius r(v) = r_top + (r_bottom - r_top) * (v + 0.5) / height, i.e. rows are the centres of
// `height` equal bands between the two radii; r_top is the outer radius unless `outer_radius_at_top` is false.
// The omni pixel sampled is (cx + r cos theta, cy - r sin theta) (or + r sin theta when clockwise), bilinearly;
// samples outside the omni image are black.
#pragma once

#include <cstdint>
#include <vector>

#include "imaging/image.h"

namespace omniloc {

struct UnwrapParams {
  double center_x = 0, center_y = 0;
  double inner_radius = 0, outer_radius = 0;  // pixels, inner < outer
  int width = 512, height = 128;
  double first_column_deg = 0;
  bool clockwise = false;
  bool outer_radius_at_top = true;  // a mirror pointing up: the horizon is near the outer edge
  void validate() const;            // std::invalid_argument on a bad field
};

// The lookup table: for every panorama pixel, the top-left tap and the two bilinear fractions.
class UnwrapMap {
 public:
  UnwrapMap(const UnwrapParams& params, int source_width, int source_height);
  // The source must have the size the map was built for (ImageError otherwise). Any channel count.
  Image apply(const Image& omni) const;
  const UnwrapParams& params() const { return params_; }
  int source_width() const { return source_width_; }
  int source_height() const { return source_height_; }

 private:
  struct Tap {
    int32_t x0, y0;  // top-left neighbour (may be -1 or size-1: the missing taps read as black)
    float fx, fy;
  };
  UnwrapParams params_;
  int source_width_, source_height_;
  std::vector<Tap> taps_;  // height * width, row-major
};

// One-shot convenience: builds the map and applies it.
Image unwrap(const Image& omni, const UnwrapParams& params);

struct MirrorCircleOptions {
  int rays = 360;                     // boundary directions sampled
  double threshold_fraction = 0.3;    // mask = grey > bg + fraction * (fg - bg)
  double fallback_inner_fraction = 0.25;  // inner radius = fraction * outer when no dark central blob is found
  int refinement_passes = 3;
};

struct MirrorCircle {
  double center_x = 0, center_y = 0, inner_radius = 0, outer_radius = 0;
  bool inner_from_blob = false;  // false: inner radius is the fallback fraction
  int boundary_points = 0;       // points kept in the final outer fit
  double rms_residual = 0;       // of the final outer fit, pixels
  UnwrapParams params(int width = 512, int height = 128) const;
};

// Finds the mirror's bright disc on the dark background: see docs/unwrap.md for the method. ImageError if no
// circle can be found (e.g. a uniform image).
MirrorCircle estimate_mirror_circle(const Image& omni, const MirrorCircleOptions& options = {});

}  // namespace omniloc
