// Geometric resampling of 8-bit images: bilinear resize and crop.
#pragma once

#include "imaging/image.h"

namespace omniloc {

// Bilinear resize with PyTorch's F.interpolate(mode="bilinear", align_corners=False, antialias=False)
// convention: pixel centres are at integer + 0.5, so output pixel x samples the input at
//   src = (x + 0.5) * in_width / out_width - 0.5, clamped below at 0,
// with the right/bottom neighbour clamped to the last pixel. Values are computed in float and rounded to the
// nearest integer. No antialiasing: a strong downscale aliases, exactly as F.interpolate does (PIL's
// BILINEAR, which widens the filter when shrinking, differs there). Any channel count.
Image resize_bilinear(const Image& image, int width, int height);
// The same into `out` (not aliasing `image`), reusing its pixel buffer and this thread's tap tables: once they
// have held an image of this size, a call allocates nothing (the Localizer's per-query resize).
void resize_bilinear_into(const Image& image, int width, int height, Image& out);

// The w x h window whose top-left pixel is (x, y); the window must lie inside the image (std::invalid_argument).
Image crop(const Image& image, int x, int y, int width, int height);

}  // namespace omniloc
