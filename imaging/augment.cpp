// The six augmentation effects (docs/augmentation.md).
#include "imaging/augment.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <stdexcept>

#include "engine/random.h"

namespace omniloc::augment {

namespace {

uint8_t to_u8(double v) { return static_cast<uint8_t>(std::clamp(std::round(v), 0.0, 255.0)); }

// Applies the same tone curve to every channel through a 256-entry table.
template <class Curve>
Image map_tones(const Image& image, Curve curve) {
  uint8_t lut[256];
  for (int i = 0; i < 256; ++i) lut[i] = to_u8(curve(static_cast<double>(i)));
  Image out = image;
  for (uint8_t& p : out.pixels) p = lut[p];
  return out;
}

void require_rgb(const Image& image, const char* what) {
  if (image.channels != 3) throw std::invalid_argument(std::string(what) + ": needs an RGB image, got " +
                                                       std::to_string(image.channels) + " channels");
}

uint64_t mix64(uint64_t x) {  // splitmix64's finaliser
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

std::string number_tag(const char* prefix, double value, double scale) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%s%03ld", prefix, std::lround(value * scale));
  return buf;
}

}  // namespace

// ---- spots --------------------------------------------------------------------------------------------------

void add_spot(Image& image, const Spot& spot, bool wrap_horizontally) {
  const double radius = spot.diameter / 2;
  if (!(radius > 0)) return;
  const int w = image.width, h = image.height, ch = image.channels;
  const int y_lo = std::max(0, static_cast<int>(std::floor(spot.center_y - radius)));
  const int y_hi = std::min(h - 1, static_cast<int>(std::ceil(spot.center_y + radius)));
  int x_lo = static_cast<int>(std::floor(spot.center_x - radius));
  int x_hi = static_cast<int>(std::ceil(spot.center_x + radius));
  // A spot as wide as the strip touches every column once; never visit a column twice.
  if (wrap_horizontally && x_hi - x_lo + 1 >= w) x_lo = 0, x_hi = w - 1;
  for (int y = y_lo; y <= y_hi; ++y) {
    for (int xs = x_lo; xs <= x_hi; ++xs) {
      int x = xs;
      if (wrap_horizontally) x = ((xs % w) + w) % w;
      else if (x < 0 || x >= w) continue;
      // Distance to the nearest copy of the centre when the strip wraps.
      double dx = std::fabs(x - spot.center_x);
      if (wrap_horizontally) {
        dx = std::fmod(dx, static_cast<double>(w));
        dx = std::min(dx, w - dx);
      }
      const double d = std::hypot(dx, y - spot.center_y);
      if (d >= radius) continue;
      const double gain = spot.intensity * 0.5 * (1 + std::cos(std::numbers::pi * d / radius));
      uint8_t* p = image.at(x, y);
      for (int c = 0; c < ch; ++c) p[c] = to_u8(p[c] + gain);
    }
  }
}

std::vector<Spot> draw_spots(Rng& rng, int width, int height, const SpotOptions& options, int intensity) {
  if (options.min_spots < 0 || options.max_spots < options.min_spots || options.min_diameter <= 0 ||
      options.max_diameter < options.min_diameter)
    throw std::invalid_argument("SpotOptions: need 0 <= min_spots <= max_spots and 0 < min_diameter <= max_diameter");
  const int count = options.min_spots + static_cast<int>(rng.uniform_int(options.max_spots - options.min_spots + 1));
  std::vector<Spot> spots;
  for (int i = 0; i < count; ++i) {
    Spot s;
    s.diameter = options.min_diameter + static_cast<double>(rng.uniform_int(options.max_diameter - options.min_diameter + 1));
    s.center_x = rng.uniform01() * width;
    s.center_y = rng.uniform01() * height;
    s.intensity = intensity;
    spots.push_back(s);
  }
  return spots;
}

// ---- tones --------------------------------------------------------------------------------------------------

Image brighten(const Image& image, double k) {
  return map_tones(image, [k](double i) { return i + k * (255.0 - i); });
}

Image darken(const Image& image, double k) {
  return map_tones(image, [k](double i) { return i * (1.0 - k); });
}

Image adjust_contrast(const Image& image, double c, double pivot) {
  return map_tones(image, [c, pivot](double i) { return pivot + c * (i - pivot); });
}

// ---- saturation ---------------------------------------------------------------------------------------------

Image scale_saturation(const Image& image, double s) {
  require_rgb(image, "scale_saturation");
  Image out = image;
  const size_t n = static_cast<size_t>(image.width) * image.height;
  for (size_t i = 0; i < n; ++i) {
    uint8_t* p = &out.pixels[i * 3];
    const double r = p[0], g = p[1], b = p[2];
    const double v = std::max({r, g, b}), mn = std::min({r, g, b});
    if (v <= 0 || v == mn) continue;  // black or grey: no hue, saturation 0 stays 0
    const double sat = (v - mn) / v;
    const double delta = v - mn;
    double hue;  // in [0, 6), sixths of the colour wheel
    if (v == r) hue = (g - b) / delta;
    else if (v == g) hue = 2.0 + (b - r) / delta;
    else hue = 4.0 + (r - g) / delta;
    if (hue < 0) hue += 6.0;
    const double s2 = std::min(1.0, sat * s);
    const int sector = std::min(5, static_cast<int>(hue));
    const double f = hue - sector;
    const double pv = v * (1 - s2), qv = v * (1 - s2 * f), tv = v * (1 - s2 * (1 - f));
    double rgb[3];
    switch (sector) {
      case 0: rgb[0] = v, rgb[1] = tv, rgb[2] = pv; break;
      case 1: rgb[0] = qv, rgb[1] = v, rgb[2] = pv; break;
      case 2: rgb[0] = pv, rgb[1] = v, rgb[2] = tv; break;
      case 3: rgb[0] = pv, rgb[1] = qv, rgb[2] = v; break;
      case 4: rgb[0] = tv, rgb[1] = pv, rgb[2] = v; break;
      default: rgb[0] = v, rgb[1] = pv, rgb[2] = qv; break;
    }
    for (int c = 0; c < 3; ++c) p[c] = to_u8(rgb[c]);
  }
  return out;
}

// ---- rotation -----------------------------------------------------------------------------------------------

int rotation_shift_columns(int step, int width, int steps_per_turn) {
  if (steps_per_turn <= 0 || width <= 0) throw std::invalid_argument("rotation: width and steps_per_turn must be positive");
  // round(step * width / steps_per_turn) in exact integer arithmetic (half away from zero), then mod width.
  const int64_t num = static_cast<int64_t>(step) * width;
  const int64_t shift = num >= 0 ? (2 * num + steps_per_turn) / (2 * steps_per_turn)
                                 : -((-2 * num + steps_per_turn) / (2 * steps_per_turn));
  return static_cast<int>(((shift % width) + width) % width);
}

namespace {
Image shift_columns(const Image& image, int shift) {
  const int w = image.width, ch = image.channels;
  Image out = Image::blank(w, image.height, ch);
  for (int y = 0; y < image.height; ++y)
    for (int u = 0; u < w; ++u) {
      const uint8_t* src = image.at((u + shift) % w, y);
      std::copy(src, src + ch, out.at(u, y));
    }
  return out;
}
}  // namespace

Image rotate_panorama(const Image& image, int step, int steps_per_turn) {
  return shift_columns(image, rotation_shift_columns(step, image.width, steps_per_turn));
}

Image rotate_panorama_between(const Image& image, int from_step, int to_step, int steps_per_turn) {
  const int w = image.width;
  const int shift = rotation_shift_columns(to_step, w, steps_per_turn) - rotation_shift_columns(from_step, w, steps_per_turn);
  return shift_columns(image, ((shift % w) + w) % w);
}

// ---- the datasets -------------------------------------------------------------------------------------------

const char* effect_name(Effect effect) {
  switch (effect) {
    case Effect::Spotlights: return "spotlights";
    case Effect::Shadows: return "shadows";
    case Effect::BrightnessDarkness: return "brightness-darkness";
    case Effect::Contrast: return "contrast";
    case Effect::Saturation: return "saturation";
    case Effect::Rotation: return "rotation";
  }
  return "?";
}

int effect_dataset_index(Effect effect) { return static_cast<int>(effect); }

int copies_per_image(Effect effect, const AugmentOptions& o) {
  switch (effect) {
    case Effect::Spotlights: return static_cast<int>(o.spotlights.intensities.size());
    case Effect::Shadows: return static_cast<int>(o.shadows.intensities.size());
    case Effect::BrightnessDarkness: return static_cast<int>(o.brighten.size() + o.darken.size());
    case Effect::Contrast: return static_cast<int>(o.contrast.size());
    case Effect::Saturation: return static_cast<int>(o.saturation.size());
    case Effect::Rotation: return o.rotations;
  }
  return 0;
}

uint64_t image_seed(uint64_t seed, std::string_view key) {
  uint64_t h = 0xcbf29ce484222325ull;  // FNV-1a over the key
  for (unsigned char c : key) h = (h ^ c) * 0x100000001b3ull;
  return mix64(seed ^ mix64(h));
}

std::vector<AugmentedCopy> make_copies(const Image& image, Effect effect, const AugmentOptions& o, uint64_t seed) {
  require_rgb(image, effect_name(effect));
  std::vector<AugmentedCopy> out;
  auto spots = [&](const SpotOptions& so, const char* prefix) {
    for (size_t level = 0; level < so.intensities.size(); ++level) {
      // Each copy has its own stream, so changing one level's settings leaves the others' spots in place.
      Rng rng(mix64(seed ^ mix64(static_cast<uint64_t>(effect) * 1000 + level)));
      Image im = image;
      for (const Spot& s : draw_spots(rng, im.width, im.height, so, so.intensities[level])) add_spot(im, s);
      out.push_back({number_tag(prefix, std::abs(so.intensities[level]), 1), std::move(im), 0});
    }
  };
  switch (effect) {
    case Effect::Spotlights: spots(o.spotlights, "spot"); break;
    case Effect::Shadows: spots(o.shadows, "shadow"); break;
    case Effect::BrightnessDarkness:
      for (double k : o.brighten) out.push_back({number_tag("bright", k, 100), brighten(image, k), 0});
      for (double k : o.darken) out.push_back({number_tag("dark", k, 100), darken(image, k), 0});
      break;
    case Effect::Contrast:
      for (double c : o.contrast) out.push_back({number_tag("contrast", c, 100), adjust_contrast(image, c, o.contrast_pivot), 0});
      break;
    case Effect::Saturation:
      for (double s : o.saturation) out.push_back({number_tag("sat", s, 100), scale_saturation(image, s), 0});
      break;
    case Effect::Rotation:
      if (o.rotations < 0 || o.rotations >= o.rotation_steps_per_turn)
        throw std::invalid_argument("rotation: need 0 <= rotations < steps_per_turn (" +
                                    std::to_string(o.rotation_steps_per_turn) + ")");
      for (int i = 1; i <= o.rotations; ++i) {
        const double deg = 360.0 * i / o.rotation_steps_per_turn;
        out.push_back({number_tag("rot", deg, 1), rotate_panorama(image, i, o.rotation_steps_per_turn),
                       deg * std::numbers::pi / 180.0});
      }
      break;
  }
  return out;
}

}  // namespace omniloc::augment
