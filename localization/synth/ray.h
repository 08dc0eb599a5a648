// 2D ray intersections with the plan's walls and furniture footprints (the renderer and the sun map share them).
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>

#include "localization/synth/building.h"

namespace omniloc::synth {

// Distance t > 0 along the ray o + t d (d unit) to segment a-b, and the position u along the segment (metres
// from a); false if the ray misses it.
inline bool ray_segment(double ox, double oy, double dx, double dy, const Vec2& a, const Vec2& b, double* t,
                        double* u) {
  const double ex = b.x - a.x, ey = b.y - a.y;
  const double denom = dx * ey - dy * ex;
  if (std::fabs(denom) < 1e-12) return false;  // parallel
  const double wx = a.x - ox, wy = a.y - oy;
  const double tt = (wx * ey - wy * ex) / denom;
  const double s = (wx * dy - wy * dx) / denom;
  if (tt <= 1e-9 || s < 0 || s > 1) return false;
  *t = tt;
  *u = s * std::hypot(ex, ey);
  return true;
}

// Entry and exit distances of the ray through a rectangle (slab method); false if it misses or lies behind.
// `axis` receives the entry face: 0 = x face, 1 = y face.
inline bool ray_rect(double ox, double oy, double dx, double dy, const Rect& r, double* t_in, double* t_out,
                     int* axis) {
  double t0 = -std::numeric_limits<double>::infinity(), t1 = std::numeric_limits<double>::infinity();
  int ax = 0;
  if (std::fabs(dx) < 1e-12) {
    if (ox < r.x0 || ox > r.x1) return false;
  } else {
    double a = (r.x0 - ox) / dx, b = (r.x1 - ox) / dx;
    if (a > b) std::swap(a, b);
    t0 = a;
    t1 = b;
  }
  if (std::fabs(dy) < 1e-12) {
    if (oy < r.y0 || oy > r.y1) return false;
  } else {
    double a = (r.y0 - oy) / dy, b = (r.y1 - oy) / dy;
    if (a > b) std::swap(a, b);
    if (a > t0) {
      t0 = a;
      ax = 1;
    }
    t1 = std::min(t1, b);
  }
  if (t1 < t0 || t1 <= 1e-9) return false;
  *t_in = std::max(t0, 0.0);
  *t_out = t1;
  *axis = ax;
  return true;
}

}  // namespace omniloc::synth
