// Omni -> panorama unwrapping through a precomputed bilinear lookup table, and the mirror-circle estimate.
#include "imaging/unwrap.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <string>

namespace omniloc {

void UnwrapParams::validate() const {
  auto bad = [](const std::string& what) { throw std::invalid_argument("UnwrapParams: " + what); };
  if (width <= 0 || height <= 0 || width > 16384 || height > 16384)
    bad("panorama size " + std::to_string(width) + "x" + std::to_string(height) + " must be 1..16384 per side");
  if (!std::isfinite(center_x) || !std::isfinite(center_y) || !std::isfinite(first_column_deg))
    bad("centre and first-column angle must be finite");
  if (!std::isfinite(inner_radius) || !std::isfinite(outer_radius) || inner_radius < 0 ||
      outer_radius <= inner_radius)
    bad("radii must satisfy 0 <= inner (" + std::to_string(inner_radius) + ") < outer (" +
        std::to_string(outer_radius) + ")");
}

UnwrapMap::UnwrapMap(const UnwrapParams& params, int source_width, int source_height)
    : params_(params), source_width_(source_width), source_height_(source_height) {
  params.validate();
  if (source_width <= 0 || source_height <= 0) throw std::invalid_argument("UnwrapMap: empty source image size");
  const int w = params.width, h = params.height;
  taps_.resize(static_cast<size_t>(w) * h);
  const double r_top = params.outer_radius_at_top ? params.outer_radius : params.inner_radius;
  const double r_bottom = params.outer_radius_at_top ? params.inner_radius : params.outer_radius;
  const double turn = params.clockwise ? 1.0 : -1.0;  // y grows downwards: counterclockwise on screen is -y
  // Samples far outside the image all read as black; clamping keeps the integer taps in range.
  const double lo = -2.0, hi_x = source_width + 1.0, hi_y = source_height + 1.0;
  for (int u = 0; u < w; ++u) {
    const double theta = (params.first_column_deg + 360.0 * u / w) * std::numbers::pi / 180.0;
    const double c = std::cos(theta), s = std::sin(theta);
    for (int v = 0; v < h; ++v) {
      const double r = r_top + (r_bottom - r_top) * (v + 0.5) / h;
      const double sx = std::clamp(params.center_x + r * c, lo, hi_x);
      const double sy = std::clamp(params.center_y + turn * r * s, lo, hi_y);
      const double fx0 = std::floor(sx), fy0 = std::floor(sy);
      taps_[static_cast<size_t>(v) * w + u] = {static_cast<int32_t>(fx0), static_cast<int32_t>(fy0),
                                               static_cast<float>(sx - fx0), static_cast<float>(sy - fy0)};
    }
  }
}

Image UnwrapMap::apply(const Image& omni) const {
  if (omni.width != source_width_ || omni.height != source_height_)
    throw ImageError("unwrap: image is " + std::to_string(omni.width) + "x" + std::to_string(omni.height) +
                     " but the map was built for " + std::to_string(source_width_) + "x" +
                     std::to_string(source_height_));
  const int w = params_.width, h = params_.height, ch = omni.channels;
  Image pano = Image::blank(w, h, ch);
  const int sw = source_width_, sh = source_height_;
#pragma omp parallel for schedule(static)
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const Tap& t = taps_[static_cast<size_t>(v) * w + u];
      const bool x0_in = t.x0 >= 0 && t.x0 < sw, x1_in = t.x0 + 1 >= 0 && t.x0 + 1 < sw;
      const bool y0_in = t.y0 >= 0 && t.y0 < sh, y1_in = t.y0 + 1 >= 0 && t.y0 + 1 < sh;
      const float w00 = (1 - t.fx) * (1 - t.fy), w10 = t.fx * (1 - t.fy), w01 = (1 - t.fx) * t.fy, w11 = t.fx * t.fy;
      uint8_t* dst = pano.at(u, v);
      for (int k = 0; k < ch; ++k) {
        float acc = 0.0f;
        if (y0_in && x0_in) acc += w00 * omni.at(t.x0, t.y0)[k];
        if (y0_in && x1_in) acc += w10 * omni.at(t.x0 + 1, t.y0)[k];
        if (y1_in && x0_in) acc += w01 * omni.at(t.x0, t.y0 + 1)[k];
        if (y1_in && x1_in) acc += w11 * omni.at(t.x0 + 1, t.y0 + 1)[k];
        dst[k] = static_cast<uint8_t>(std::clamp(std::lround(acc), 0L, 255L));
      }
    }
  }
  return pano;
}

Image unwrap(const Image& omni, const UnwrapParams& params) {
  return UnwrapMap(params, omni.width, omni.height).apply(omni);
}

// ---------------------------------------------------------------------------------------------------------
// Mirror circle estimate.

namespace {

struct Grey {
  int w, h;
  std::vector<float> v;
  float at(int x, int y) const { return v[static_cast<size_t>(y) * w + x]; }
  // Bilinear with the border clamped; callers stay inside the image.
  float sample(double x, double y) const {
    x = std::clamp(x, 0.0, w - 1.0);
    y = std::clamp(y, 0.0, h - 1.0);
    const int x0 = std::min(static_cast<int>(x), w - 1), y0 = std::min(static_cast<int>(y), h - 1);
    const int x1 = std::min(x0 + 1, w - 1), y1 = std::min(y0 + 1, h - 1);
    const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
    return (1 - fy) * ((1 - fx) * at(x0, y0) + fx * at(x1, y0)) + fy * ((1 - fx) * at(x0, y1) + fx * at(x1, y1));
  }
  bool inside(double x, double y) const { return x >= 0 && y >= 0 && x <= w - 1.0 && y <= h - 1.0; }
};

Grey to_grey(const Image& im) {
  Grey g{im.width, im.height, std::vector<float>(static_cast<size_t>(im.width) * im.height)};
  for (size_t i = 0; i < g.v.size(); ++i) {
    float s = 0;
    for (int c = 0; c < im.channels; ++c) s += im.pixels[i * im.channels + c];
    g.v[i] = s / static_cast<float>(im.channels);
  }
  return g;
}

float percentile(std::vector<float> values, double q) {
  const size_t k = std::min(values.size() - 1, static_cast<size_t>(q * (values.size() - 1)));
  std::nth_element(values.begin(), values.begin() + k, values.end());
  return values[k];
}

struct Circle {
  double cx, cy, r;
};

// Kasa's algebraic fit, x^2 + y^2 + D x + E y + F = 0, on points centred at their mean for conditioning.
bool fit_circle(const std::vector<std::array<double, 2>>& pts, Circle* out) {
  if (pts.size() < 3) return false;
  double mx = 0, my = 0;
  for (const auto& p : pts) mx += p[0], my += p[1];
  mx /= pts.size();
  my /= pts.size();
  double a[3][4] = {};
  for (const auto& p : pts) {
    const double x = p[0] - mx, y = p[1] - my, z = -(x * x + y * y);
    const double row[3] = {x, y, 1.0};
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) a[i][j] += row[i] * row[j];
      a[i][3] += row[i] * z;
    }
  }
  // Gaussian elimination with partial pivoting on the 3x3 normal equations.
  for (int col = 0; col < 3; ++col) {
    int piv = col;
    for (int r = col + 1; r < 3; ++r)
      if (std::fabs(a[r][col]) > std::fabs(a[piv][col])) piv = r;
    if (std::fabs(a[piv][col]) < 1e-12) return false;
    for (int j = 0; j < 4; ++j) std::swap(a[col][j], a[piv][j]);
    for (int r = 0; r < 3; ++r) {
      if (r == col) continue;
      const double f = a[r][col] / a[col][col];
      for (int j = col; j < 4; ++j) a[r][j] -= f * a[col][j];
    }
  }
  const double d = a[0][3] / a[0][0], e = a[1][3] / a[1][1], f = a[2][3] / a[2][2];
  const double r2 = d * d / 4 + e * e / 4 - f;
  if (!(r2 > 0)) return false;
  *out = {mx - d / 2, my - e / 2, std::sqrt(r2)};
  return true;
}

constexpr double kStep = 0.5;  // pixels between samples along a ray
constexpr int kRun = 3;        // consecutive above-threshold samples that count as "inside the mirror"

// Scans a ray inwards from the image border; returns the radius where the grey level first crosses the
// threshold (linearly interpolated), or a negative value if the ray starts inside the mirror or never enters.
double outer_crossing(const Grey& g, double cx, double cy, double c, double s, double threshold) {
  double r = 0;
  while (g.inside(cx + (r + kStep) * c, cy + (r + kStep) * s)) r += kStep;
  if (g.sample(cx + r * c, cy + r * s) > threshold) return -1;  // the disc is cut by the image border here
  float prev = g.sample(cx + r * c, cy + r * s);
  for (double q = r - kStep; q >= 0; q -= kStep) {
    const float cur = g.sample(cx + q * c, cy + q * s);
    if (cur > threshold) {
      bool run = true;
      for (int k = 1; k < kRun && run; ++k) {
        const double qq = q - k * kStep;
        run = qq >= 0 && g.sample(cx + qq * c, cy + qq * s) > threshold;
      }
      if (run) return q + kStep * (cur - threshold) / (cur - prev);
    }
    prev = cur;
  }
  return -1;
}

float median_of(std::vector<float> v) { return percentile(std::move(v), 0.5); }

// Moves an edge found near radius r0 on the ray (c, s) to where the grey level crosses halfway between the
// ray's own level just inside (radii r0 - 4 .. r0 - 1.5) and just outside (r0 + 1.5 .. r0 + 4): a threshold
// fixed for the whole image sits closer to one side on rays whose content is dark or bright, which biases the
// crossing by up to a pixel; the local half level does not. Returns a negative value if the two levels differ
// by less than min_contrast or no crossing lies within 2.5 px of r0.
double refine_edge(const Grey& g, double cx, double cy, double c, double s, double r0, double min_contrast) {
  constexpr double kFine = 0.25;
  if (r0 < 5 || !g.inside(cx + (r0 + 4) * c, cy + (r0 + 4) * s)) return -1;
  auto at = [&](double r) { return g.sample(cx + r * c, cy + r * s); };
  std::vector<float> inner, outer;
  for (double d = 1.5; d <= 4.0 + 1e-9; d += kFine) inner.push_back(at(r0 - d)), outer.push_back(at(r0 + d));
  const float lo = median_of(inner), hi = median_of(outer);
  if (std::fabs(hi - lo) < min_contrast) return -1;
  const float half = 0.5f * (lo + hi);
  double best = -1;
  float prev = at(r0 - 2.5) - half;
  for (double r = r0 - 2.5 + kFine; r <= r0 + 2.5 + 1e-9; r += kFine) {
    const float cur = at(r) - half;
    if ((prev <= 0) != (cur <= 0)) {
      const double x = r - kFine + kFine * prev / (prev - cur);
      if (best < 0 || std::fabs(x - r0) < std::fabs(best - r0)) best = x;
    }
    prev = cur;
  }
  return best;
}

// Fits a circle, then repeatedly drops points whose residual exceeds max(0.5 px, 3 robust sigmas (1.4826 x the
// median absolute residual)) and refits, until no more points go: a bright object touching the rim or a dark
// corner of the scene gives a few points far off the circle, which would pull a plain least-squares fit.
bool robust_fit_circle(const std::vector<std::array<double, 2>>& pts, Circle* out,
                       std::vector<std::array<double, 2>>* kept_out) {
  std::vector<std::array<double, 2>> kept = pts;
  Circle fit;
  if (!fit_circle(kept, &fit)) return false;
  for (int iteration = 0; iteration < 10; ++iteration) {
    std::vector<float> res;
    for (const auto& p : kept)
      res.push_back(static_cast<float>(std::fabs(std::hypot(p[0] - fit.cx, p[1] - fit.cy) - fit.r)));
    const double cut = std::max(0.5, 3.0 * 1.4826 * median_of(res));
    std::vector<std::array<double, 2>> next;
    for (size_t i = 0; i < kept.size(); ++i)
      if (res[i] <= cut) next.push_back(kept[i]);
    if (next.size() == kept.size()) break;
    Circle refit;
    if (!fit_circle(next, &refit)) break;
    kept.swap(next);
    fit = refit;
  }
  *out = fit;
  if (kept_out) *kept_out = std::move(kept);
  return true;
}

// The dark central blob (the camera's own reflection) and where it ends, or a negative value if there is none.
// The blob may carry rings of its own (a lens rim), and the scene just outside may be nearly uniform (a floor),
// so neither the first bright sample nor the first angular texture marks its edge reliably. What does: the
// blob's grey level b (median of the disc of radius max(2, 0.03 R) around the centre) must be below the
// image's bright level, and the angular median profile m(r) (the median over many directions of the grey at
// radius r: a ring inside the blob is in it, any single object in the scene is not) is scanned INWARDS from
// 0.7 R; the outermost radius where m(r) is back at the blob's level (within max(6, 3 sigma of the disc's
// noise)) lies just inside the blob's edge, whatever rings the blob holds further in. The edge is where m(r)
// crosses halfway between that level and the scene's level just outside; each ray then refines it
// (refine_edge) and the median of the rays is kept.
double estimate_blob_radius(const Grey& g, const Circle& mirror, double bright_level, int rays) {
  const double disc = std::max(2.0, 0.03 * mirror.r);
  std::vector<float> centre;
  const int x0 = static_cast<int>(std::floor(mirror.cx - disc)), x1 = static_cast<int>(std::ceil(mirror.cx + disc));
  const int y0 = static_cast<int>(std::floor(mirror.cy - disc)), y1 = static_cast<int>(std::ceil(mirror.cy + disc));
  for (int y = y0; y <= y1; ++y)
    for (int x = x0; x <= x1; ++x)
      if (x >= 0 && y >= 0 && x < g.w && y < g.h && std::hypot(x - mirror.cx, y - mirror.cy) <= disc)
        centre.push_back(g.at(x, y));
  if (centre.size() < 5) return -1;
  const float blob = median_of(centre);
  if (blob >= bright_level) return -1;
  std::vector<float> deviation;
  for (float v : centre) deviation.push_back(std::fabs(v - blob));
  const double tolerance = std::max(6.0, 3.0 * 1.4826 * median_of(deviation));
  // Angular median profile from the centre to 0.7 R, every 0.25 px.
  constexpr double kFine = 0.25;
  const int angles = std::max(720, rays);
  const int n = static_cast<int>(0.7 * mirror.r / kFine) + 1;
  std::vector<double> cs(angles), sn(angles);
  for (int a = 0; a < angles; ++a) {
    cs[a] = std::cos(2 * std::numbers::pi * a / angles);
    sn[a] = std::sin(2 * std::numbers::pi * a / angles);
  }
  std::vector<float> profile(n), ring(angles);
  for (int k = 0; k < n; ++k) {
    const double r = k * kFine;
    for (int a = 0; a < angles; ++a) ring[a] = g.sample(mirror.cx + r * cs[a], mirror.cy + r * sn[a]);
    profile[k] = median_of(ring);
  }
  const int k_min = static_cast<int>(std::ceil(disc / kFine));
  int k_plateau = -1;
  for (int k = n - 1; k >= k_min; --k)
    if (profile[k] <= blob + tolerance) {
      k_plateau = k;
      break;
    }
  if (k_plateau < 0 || k_plateau + static_cast<int>(4.0 / kFine) >= n) return -1;  // no edge inside 0.7 R
  std::vector<float> outside(profile.begin() + k_plateau + static_cast<int>(1.5 / kFine),
                             profile.begin() + k_plateau + static_cast<int>(4.0 / kFine) + 1);
  const float scene = median_of(outside);
  // The first sample within the tolerance may still be on the edge's slope: go down to the blob's level.
  while (k_plateau > k_min && profile[k_plateau - 1] <= profile[k_plateau]) --k_plateau;
  const double min_contrast = std::max(10.0, tolerance);
  if (scene - profile[k_plateau] < min_contrast) return -1;  // the scene is as dark as the blob: no usable edge
  const float half = 0.5f * (profile[k_plateau] + scene);
  double edge = -1;
  for (int k = k_plateau + 1; k < n; ++k)
    if (profile[k] >= half) {
      edge = (k - 1 + (half - profile[k - 1]) / (profile[k] - profile[k - 1])) * kFine;
      break;
    }
  if (edge < 0) return -1;
  // Per ray (a blob a little off the mirror's centre blurs the profile): the median of the refined edges.
  std::vector<float> per_ray;
  for (int a = 0; a < angles; a += std::max(1, angles / std::max(8, rays))) {
    const double r = refine_edge(g, mirror.cx, mirror.cy, cs[a], sn[a], edge, min_contrast);
    if (r > 0) per_ray.push_back(static_cast<float>(r));
  }
  if (per_ray.size() * 4 >= static_cast<size_t>(std::max(8, rays))) edge = median_of(per_ray);
  return edge;
}

}  // namespace

UnwrapParams MirrorCircle::params(int width, int height) const {
  UnwrapParams p;
  p.center_x = center_x;
  p.center_y = center_y;
  p.inner_radius = inner_radius;
  p.outer_radius = outer_radius;
  p.width = width;
  p.height = height;
  return p;
}

MirrorCircle estimate_mirror_circle(const Image& omni, const MirrorCircleOptions& options) {
  if (omni.width < 16 || omni.height < 16)
    throw ImageError("mirror circle: image " + std::to_string(omni.width) + "x" + std::to_string(omni.height) +
                     " is too small (at least 16x16)");
  const Grey g = to_grey(omni);
  // Background level from the four corners (outside the mirror on every catadioptric camera), mirror level
  // from the bright quarter of the image.
  const int pw = std::max(2, omni.width / 16), ph = std::max(2, omni.height / 16);
  std::vector<float> corners;
  for (int y = 0; y < ph; ++y)
    for (int x = 0; x < pw; ++x)
      for (auto [xx, yy] : {std::pair{x, y}, {g.w - 1 - x, y}, {x, g.h - 1 - y}, {g.w - 1 - x, g.h - 1 - y}})
        corners.push_back(g.at(xx, yy));
  const float bg = percentile(corners, 0.5);
  const float fg = percentile(g.v, 0.75);
  if (fg - bg < 10.0f)
    throw ImageError("mirror circle: no contrast between the corners (grey " + std::to_string(bg) +
                     ") and the image (75th percentile " + std::to_string(fg) + "); give --center and --radii");
  const double threshold = bg + options.threshold_fraction * (fg - bg);
  // Start from the centroid of the bright mask.
  double sx = 0, sy = 0, n = 0;
  for (int y = 0; y < g.h; ++y)
    for (int x = 0; x < g.w; ++x)
      if (g.at(x, y) > threshold) sx += x, sy += y, n += 1;
  if (n < 16) throw ImageError("mirror circle: no bright disc found");
  Circle circle{sx / n, sy / n, std::sqrt(n / std::numbers::pi)};
  MirrorCircle result;
  const int rays = std::max(8, options.rays);
  // Rim points need a local step of at least a third of the disc's contrast to be refined; weaker ones (a
  // dark part of the scene at the rim) keep the threshold crossing and are left to the robust fit.
  const double rim_contrast = std::max(5.0, 0.33 * (fg - bg));
  for (int pass = 0; pass < std::max(1, options.refinement_passes); ++pass) {
    std::vector<std::array<double, 2>> pts;
    for (int k = 0; k < rays; ++k) {
      const double t = 2 * std::numbers::pi * k / rays, c = std::cos(t), s = std::sin(t);
      double r = outer_crossing(g, circle.cx, circle.cy, c, s, threshold);
      if (r <= 0) continue;
      const double refined = refine_edge(g, circle.cx, circle.cy, c, s, r, rim_contrast);
      if (refined > 0) r = refined;
      pts.push_back({circle.cx + r * c, circle.cy + r * s});
    }
    Circle fit;
    std::vector<std::array<double, 2>> kept;
    if (!robust_fit_circle(pts, &fit, &kept)) throw ImageError("mirror circle: too few boundary points for a fit");
    circle = fit;
    double ss = 0;
    for (const auto& p : kept) ss += std::pow(std::hypot(p[0] - fit.cx, p[1] - fit.cy) - fit.r, 2);
    result.boundary_points = static_cast<int>(kept.size());
    result.rms_residual = std::sqrt(ss / kept.size());
  }
  result.center_x = circle.cx;
  result.center_y = circle.cy;
  result.outer_radius = circle.r;
  const double blob = estimate_blob_radius(g, circle, fg, rays);
  if (blob >= std::max(3.0, 0.03 * circle.r) && blob <= 0.7 * circle.r) {
    result.inner_radius = blob;
    result.inner_from_blob = true;
  } else {
    result.inner_radius = options.fallback_inner_fraction * circle.r;
  }
  return result;
}

}  // namespace omniloc
