// The HTML report rendered by a real browser: headless Chromium (Debian's `chromium`, installed by
// scripts/install_deps.sh --test) takes a screenshot of a report built from a known evaluation, and the
// screenshot must show what the report draws: each condition's box in its colour (inline SVG) and the worst
// queries' pictures (embedded JPEG data URIs). A report that Chromium cannot parse, or that renders blank, or
// whose images are broken, fails here; the string checks in test_demo_end_to_end.cpp cannot see that.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>

#include "imaging/image.h"
#include "localization/report.h"
#include "test_util.h"

namespace omniloc {
namespace {

namespace fs = std::filesystem;

// The first `chromium` (or chromium-browser) on PATH; empty if none.
std::string find_chromium() {
  const char* path = std::getenv("PATH");
  std::string dirs = path ? path : "/usr/bin:/bin";
  size_t start = 0;
  while (start <= dirs.size()) {
    const size_t end = std::min(dirs.find(':', start), dirs.size());
    const fs::path dir = dirs.substr(start, end - start);
    for (const char* name : {"chromium", "chromium-browser"}) {
      std::error_code ec;
      if (!dir.empty() && fs::is_regular_file(dir / name, ec)) return (dir / name).string();
    }
    start = end + 1;
  }
  return {};
}

struct Rgb {
  int r, g, b;
};

// Pixels whose every channel is within `tol` of `c`.
size_t count_near(const Image& img, Rgb c, int tol) {
  size_t n = 0;
  for (size_t i = 0; i + 2 < img.pixels.size(); i += img.channels) {
    const int r = img.pixels[i], g = img.pixels[i + 1], b = img.pixels[i + 2];
    n += std::abs(r - c.r) <= tol && std::abs(g - c.g) <= tol && std::abs(b - c.b) <= tol;
  }
  return n;
}

// A query/map picture: a pure magenta block (a colour nowhere in the report's palette) on a grey ramp.
void write_picture(const std::string& path) {
  Image img = Image::blank(128, 32, 3, 0);
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      uint8_t* p = &img.pixels[(static_cast<size_t>(y) * img.width + x) * 3];
      const bool block = x >= 32 && x < 96;
      p[0] = block ? 255 : static_cast<uint8_t>(x);
      p[1] = block ? 0 : static_cast<uint8_t>(x);
      p[2] = block ? 255 : static_cast<uint8_t>(x);
    }
  write_image(path, img);
}

TEST(ReportInBrowser, ChromiumDrawsTheBoxPlotsAndTheEmbeddedPictures) {
  const std::string chromium = find_chromium();
  ASSERT_FALSE(chromium.empty()) << "headless Chromium is a declared test dependency (scripts/install_deps.sh "
                                    "--test installs Debian's `chromium`); none on PATH";
  const fs::path dir = test::temp_dir();
  const std::string picture = (dir / "query.jpeg").string();
  write_picture(picture);

  // Three conditions, errors spread uniformly over 0..2 m so every box is tall (IQR ~1 m of a ~2.1 m axis).
  EvaluationResult ev;
  ev.conditions = {"TestCloudy", "TestNight", "TestSunny"};
  ev.room_names = {"corridor", "kitchen", "office"};
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> error(0.0, 2.0);
  for (const std::string& c : ev.conditions)
    for (int i = 0; i < 40; ++i) {
      QueryRecord r;
      r.condition = c;
      r.image = picture;
      r.map_image = picture;
      r.true_room = ev.room_names[i % 3];
      r.pred_room = ev.room_names[(i % 7 == 0 ? i + 1 : i) % 3];
      r.true_x = i * 0.2;
      r.true_y = 1.0;
      r.error_m = error(rng);
      r.est_x = r.true_x + r.error_m;
      r.est_y = 1.0;
      r.network_ms = 5;
      ev.records.push_back(r);
    }
  for (const std::string& c : ev.conditions) {
    std::vector<QueryRecord> of_c;
    for (const auto& r : ev.records)
      if (r.condition == c) of_c.push_back(r);
    ev.stats[c] = compute_error_stats(of_c);
  }
  ev.stats["all"] = compute_error_stats(ev.records);
  ReportInputs in;
  in.evaluation = &ev;
  in.model_description = "browser test";
  for (int e = 1; e <= 3; ++e) in.training_history.push_back({e, 1.0 / e, 0.3 * e, 1.2 / e, 0.25 * e, 1, 10, e == 3});
  const std::string html = (dir / "report.html").string();
  write_report(html, in);

  const std::string shot = (dir / "screenshot.png").string();
  const std::string cmd = "timeout 120 '" + chromium + "' --headless --no-sandbox --disable-gpu --disable-dev-shm-usage" +
                          " --hide-scrollbars --user-data-dir='" + (dir / "profile").string() +
                          "' --window-size=1280,6000 --screenshot='" + shot + "' 'file://" + html + "' >'" +
                          (dir / "chromium.log").string() + "' 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd << " (log: " << (dir / "chromium.log").string() << ")";
  const Image img = read_image(shot);
  ASSERT_EQ(img.width, 1280);
  ASSERT_EQ(img.height, 6000);

  // Each box is its condition's colour at fill-opacity 0.35 over white: 0.35 c + 0.65 * 255 per channel. A box
  // is up to 80 x ~120 CSS px here; 1000 pixels is a small fraction of it, far above what anti-aliased strokes
  // or text could produce. Tolerance 6 per channel: Chromium's blending rounds, colour management is off.
  const Rgb condition_colors[] = {{31, 119, 180}, {255, 127, 14}, {44, 160, 44}};
  for (const Rgb& c : condition_colors) {
    const Rgb fill{static_cast<int>(0.35 * c.r + 0.65 * 255 + 0.5), static_cast<int>(0.35 * c.g + 0.65 * 255 + 0.5),
                   static_cast<int>(0.35 * c.b + 0.65 * 255 + 0.5)};
    EXPECT_GE(count_near(img, fill, 6), 1000u) << "box fill " << fill.r << "," << fill.g << "," << fill.b;
  }
  // The worst queries (6 per condition, each with its query and map picture) show the magenta block: 64 x 32
  // source pixels per picture, at least once at full size. Tolerance 24: JPEG's chroma subsampling blurs it.
  EXPECT_GE(count_near(img, {255, 0, 255}, 24), 64u * 32u * 6u) << "embedded pictures not drawn";
  // And the page is not mostly blank: the report's text, tables and plots cover a good part of the first screen.
  size_t non_white = 0;
  for (size_t i = 0; i + 2 < img.pixels.size() && i < size_t{1280} * 1000 * img.channels; i += img.channels)
    non_white += img.pixels[i] < 240 || img.pixels[i + 1] < 240 || img.pixels[i + 2] < 240;
  EXPECT_GE(non_white, 10000u);
}

}  // namespace
}  // namespace omniloc
