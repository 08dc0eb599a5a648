// The six data-augmentation effects of Cabrera et al. on 8-bit panoramas, each deterministic for a seed.
// Every number, and why it is physically sensible, is in docs/augmentation.md.
//
//   AugmentOptions opt;                                    // the paper's parameters
//   uint64_t seed = image_seed(42, "KT-A/t1.0_x1_y2_a0.jpeg");
//   for (const AugmentedCopy& c : make_copies(pano, Effect::Spotlights, opt, seed)) write_image(..., c.image);
//
// All pixel arithmetic is done in double and rounded to the nearest integer (ties away from zero), then
// clamped to 0..255; every effect applies the same curve to R, G and B except saturation (HSV) and rotation.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "imaging/image.h"

namespace omniloc {

class Rng;

namespace augment {

// ---- 1 and 2: spotlights and shadows ------------------------------------------------------------------------
// A circular spot added to every channel: intensity * 0.5 * (1 + cos(pi * d / R)) for d < R = diameter / 2,
// where d is the distance from the pixel centre (integer coordinates) to the spot centre. Full intensity at the
// centre, half at d = R / 2, nothing beyond the diameter. The panorama is a closed 360-degree strip, so
// horizontal distances wrap around (a spot at the right edge continues at the left) when `wrap_horizontally`.
struct Spot {
  double center_x = 0, center_y = 0, diameter = 0, intensity = 0;  // intensity < 0 for a shadow
};
void add_spot(Image& image, const Spot& spot, bool wrap_horizontally = true);

struct SpotOptions {
  int min_diameter = 15, max_diameter = 40;  // pixels, uniform integer
  int min_spots = 1, max_spots = 3;          // per copy, uniform integer
  std::vector<int> intensities;              // one copy per level
};
// The spots of one copy: count, then (diameter, centre x, centre y) per spot, drawn from `rng` in that order;
// centres uniform over the image.
std::vector<Spot> draw_spots(Rng& rng, int width, int height, const SpotOptions& options, int intensity);

// ---- 3: brightness and darkness ----------------------------------------------------------------------------
// Brighter (sunlight, over-exposure): I + k (255 - I), lifting dark pixels most and leaving white alone.
// Darker (night, short exposure): I (1 - k), dimming bright pixels most and leaving black alone.
Image brighten(const Image& image, double k);
Image darken(const Image& image, double k);

// ---- 4: contrast: Is = pivot + c (I - pivot), the paper's pivot 64 ----------------------------------------
Image adjust_contrast(const Image& image, double c, double pivot = 64.0);

// ---- 5: saturation: RGB -> HSV (exact, in double), S *= s clamped to 1, -> RGB; H and V unchanged --------
Image scale_saturation(const Image& image, double s);

// ---- 6: rotation about the vertical axis: a circular horizontal shift of the panorama -----------------------
// Step i of `steps_per_turn` (10 degrees each with 36) shifts by round(i * width / steps_per_turn) columns,
// measured from the original (not composed step by step), so step steps_per_turn is exactly the original and
// going from step i to step j shifts by shift(j) - shift(i). Output column u shows input column
// (u + shift) mod width: with counterclockwise column order (our unwrap's default) that is what the camera sees
// after the robot turns left by the angle, i.e. heading + i * 360 / steps_per_turn degrees.
int rotation_shift_columns(int step, int width, int steps_per_turn = 36);
Image rotate_panorama(const Image& image, int step, int steps_per_turn = 36);
Image rotate_panorama_between(const Image& image, int from_step, int to_step, int steps_per_turn = 36);

// ---- The six datasets --------------------------------------------------------------------------------------
enum class Effect { Spotlights = 1, Shadows, BrightnessDarkness, Contrast, Saturation, Rotation };
inline constexpr Effect kAllEffects[] = {Effect::Spotlights, Effect::Shadows,    Effect::BrightnessDarkness,
                                         Effect::Contrast,   Effect::Saturation, Effect::Rotation};
const char* effect_name(Effect effect);  // "spotlights", ...
int effect_dataset_index(Effect effect);  // 1..6, as in DA1..DA6

struct AugmentOptions {
  SpotOptions spotlights{.intensities = {160, 145, 130, 115, 100}};
  SpotOptions shadows{.intensities = {-160, -145, -130, -115, -100}};
  std::vector<double> brighten = {0.2, 0.35, 0.5};
  std::vector<double> darken = {0.2, 0.35, 0.5};
  std::vector<double> contrast = {0.5, 0.75, 1.25, 1.5, 1.75};
  double contrast_pivot = 64.0;
  std::vector<double> saturation = {0.25, 0.5, 1.5, 2.0, 2.5};
  int rotations = 35;  // copies at steps 1..rotations
  int rotation_steps_per_turn = 36;
};

struct AugmentedCopy {
  std::string tag;                  // file-name suffix without the "__": "spot160", "rot010", ...
  Image image;
  double heading_change_rad = 0;    // non-zero for rotations only
};

// The effect copies of one image (the original is not included); a pure function of its arguments.
std::vector<AugmentedCopy> make_copies(const Image& image, Effect effect, const AugmentOptions& options,
                                       uint64_t seed);
// How many copies make_copies returns for an effect.
int copies_per_image(Effect effect, const AugmentOptions& options);

// A per-image seed from the run's seed and a stable key (the image's path relative to the dataset root), so
// the result does not depend on thread scheduling or the order files are listed in.
uint64_t image_seed(uint64_t seed, std::string_view key);

}  // namespace augment
}  // namespace omniloc
