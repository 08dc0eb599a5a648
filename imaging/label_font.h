// A tiny built-in 3x5 bitmap font for labelling preview sheets (digits, A-Z, a few signs; lower case is drawn
// as upper case, anything else as a hollow box).
#pragma once

#include <array>
#include <cstdint>
#include <string_view>

#include "imaging/image.h"

namespace omniloc {

struct TextStyle {
  int scale = 2;                              // each font pixel becomes scale x scale image pixels
  std::array<uint8_t, 3> color = {255, 255, 255};
};

// Draws `text` with its top-left corner at (x, y); pixels outside the image are skipped. Returns the x just
// past the last glyph. Glyphs are 3 wide plus 1 of spacing, 5 tall (times scale).
int draw_text(Image& image, int x, int y, std::string_view text, const TextStyle& style = {});
int text_width(std::string_view text, int scale);

}  // namespace omniloc
