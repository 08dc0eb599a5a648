// Grid layout of the augmentation preview.
#include "imaging/augment_sheet.h"

#include <algorithm>
#include <cmath>

#include "imaging/label_font.h"
#include "imaging/resize.h"

namespace omniloc::augment {

Image make_preview_sheet(const Image& panorama, const AugmentOptions& options, uint64_t seed,
                         const SheetOptions& sheet, std::vector<SheetCell>* cells) {
  const int cw = std::max(8, static_cast<int>(std::lround(panorama.width * sheet.cell_scale)));
  const int chh = std::max(4, static_cast<int>(std::lround(panorama.height * sheet.cell_scale)));
  const int label_h = 5 * sheet.label_scale + 4, gap = 4;
  struct Entry {
    int row, column;
    std::string label;
    Image image;
  };
  std::vector<Entry> entries;
  entries.push_back({0, 0, "original", panorama});
  int columns = 1;
  for (Effect e : kAllEffects) {
    auto copies = make_copies(panorama, e, options, seed);
    std::vector<size_t> shown;
    const size_t n = copies.size();
    if (e == Effect::Rotation && n > static_cast<size_t>(std::max(2, sheet.max_rotations_shown))) {
      const int k = std::max(2, sheet.max_rotations_shown);
      for (int i = 0; i < k; ++i) shown.push_back(static_cast<size_t>(std::lround(i * (n - 1.0) / (k - 1))));
    } else {
      for (size_t i = 0; i < n; ++i) shown.push_back(i);
    }
    const int row = effect_dataset_index(e);
    for (size_t c = 0; c < shown.size(); ++c) {
      auto& copy = copies[shown[c]];
      entries.push_back({row, static_cast<int>(c), "DA" + std::to_string(row) + " " + copy.tag, std::move(copy.image)});
    }
    columns = std::max(columns, static_cast<int>(shown.size()));
  }
  const int rows = 7;
  Image out = Image::blank(gap + columns * (cw + gap), gap + rows * (chh + label_h + gap), 3, 32);
  for (const Entry& en : entries) {
    const Image cell = resize_bilinear(en.image, cw, chh);
    const int x0 = gap + en.column * (cw + gap), y0 = gap + en.row * (chh + label_h + gap);
    draw_text(out, x0, y0 + 1, en.label, {.scale = sheet.label_scale});
    for (int y = 0; y < chh; ++y)
      std::copy(cell.at(0, y), cell.at(0, y) + static_cast<size_t>(cw) * 3, out.at(x0, y0 + label_h + y));
    if (cells) cells->push_back({en.row, en.column, en.label});
  }
  return out;
}

}  // namespace omniloc::augment
