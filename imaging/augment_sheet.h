// The preview sheet of `omniloc augment --preview`: one panorama and its effect copies in a labelled grid,
// like the paper's figure of the six effects.
#pragma once

#include <string>
#include <vector>

#include "imaging/augment.h"

namespace omniloc::augment {

struct SheetOptions {
  double cell_scale = 0.5;   // each cell is the panorama resized by this factor (bilinear)
  int max_rotations_shown = 7;  // rotation copies are sampled evenly, the first and last always shown
  int label_scale = 2;
};

struct SheetCell {
  int row = 0, column = 0;
  std::string label;  // "original", "spotlights spot160", ...
};

// Row 0 holds the original; rows 1..6 the copies of DA1..DA6. `cells`, if given, lists every cell drawn.
Image make_preview_sheet(const Image& panorama, const AugmentOptions& options, uint64_t seed,
                         const SheetOptions& sheet = {}, std::vector<SheetCell>* cells = nullptr);

}  // namespace omniloc::augment
