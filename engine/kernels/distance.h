// The squared Euclidean distance of two float vectors, accumulated in double: the visual map's exact
// nearest-neighbour search (localization/visual_map.cpp; AlexNet's descriptors are 9216 floats, a room of the map
// about 112 of them, 4 MB read per query).
//
// The sum has one fixed order, which every ISA's kernel follows exactly: 16 lanes, lane j taking the terms of
// elements j, j + 16, j + 32, ... (each term (double(a) - b)^2, its product and its sum rounded separately, no
// FMA), then the lanes folded pairwise: j += j + 8, then j += j + 4, j += j + 2, j += j + 1. So the distance is
// the same bits on the scalar, AVX2 and AVX-512 paths, and which map image is nearest does not depend on the CPU.
// The 16 independent chains let the adds run at their throughput (one chain took ~0.9 ms for a 112-image room of
// AlexNet's descriptors).
#pragma once

#include <cstdint>

namespace omniloc::kernels {

// On the active ISA (kernels::active_isa()); n >= 0.
double squared_distance_f64(const float* a, const float* b, int64_t n);

namespace distance_detail {

constexpr int kLanes = 16;

// The definition above, in plain loops: the scalar ISA's kernel and the tests' oracle.
inline double squared_distance_reference(const float* a, const float* b, int64_t n) {
  double acc[kLanes] = {};
  int64_t k = 0;
  for (; k + kLanes <= n; k += kLanes)
    for (int j = 0; j < kLanes; ++j) {
      const double diff = static_cast<double>(a[k + j]) - b[k + j];
      acc[j] += diff * diff;
    }
  for (int j = 0; k + j < n; ++j) {
    const double diff = static_cast<double>(a[k + j]) - b[k + j];
    acc[j] += diff * diff;
  }
  for (int width = kLanes / 2; width > 0; width /= 2)
    for (int j = 0; j < width; ++j) acc[j] += acc[j + width];
  return acc[0];
}

using SquaredDistanceFn = double (*)(const float* a, const float* b, int64_t n);
SquaredDistanceFn squared_distance_avx2();
SquaredDistanceFn squared_distance_avx512();

}  // namespace distance_detail
}  // namespace omniloc::kernels
