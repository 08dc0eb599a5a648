// `omniloc unwrap`: omnidirectional image(s) -> panorama(s) (imaging/unwrap.h), one file or a whole folder.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <optional>

#include "engine/threading.h"
#include "imaging/unwrap.h"
#include "localization/dataset.h"
#include "tools/cli.h"

namespace {

namespace fs = std::filesystem;
using namespace omniloc;
using omniloc::cli::UsageError;

// "X,Y" -> two numbers.
std::pair<double, double> parse_pair(const std::string& text, const char* option) {
  const size_t comma = text.find(',');
  try {
    if (comma == std::string::npos) throw std::invalid_argument("no comma");
    size_t used_a = 0, used_b = 0;
    const double a = std::stod(text.substr(0, comma), &used_a);
    const double b = std::stod(text.substr(comma + 1), &used_b);
    if (used_a != comma || used_b != text.size() - comma - 1) throw std::invalid_argument("trailing text");
    return {a, b};
  } catch (const std::exception&) {
    throw UsageError(std::string("--") + option + " takes two numbers as A,B, got '" + text + "'");
  }
}

// The unwrap parameters for an image of this size: from the options, and the circle estimate where missing.
UnwrapParams resolve_params(const cli::ArgParser& parsed, const Image& first, bool verbose) {
  UnwrapParams p;
  p.width = parsed.get_int("width", 512);
  p.height = parsed.get_int("height", 128);
  p.first_column_deg = parsed.get_double("first-column-deg", 0.0);
  p.clockwise = parsed.flag("clockwise");
  p.outer_radius_at_top = !parsed.flag("inner-at-top");
  const bool have_center = parsed.has("center"), have_radii = parsed.has("radii");
  if (!have_center || !have_radii) {
    const MirrorCircle m = estimate_mirror_circle(first);
    p.center_x = m.center_x;
    p.center_y = m.center_y;
    p.inner_radius = m.inner_radius;
    p.outer_radius = m.outer_radius;
    if (verbose)
      std::printf("estimated mirror circle: centre %.2f,%.2f radii %.2f,%.2f (inner %s; %d boundary points, rms %.2f px)\n",
                  m.center_x, m.center_y, m.inner_radius, m.outer_radius,
                  m.inner_from_blob ? "from the dark centre" : "fallback fraction", m.boundary_points, m.rms_residual);
  }
  if (have_center) std::tie(p.center_x, p.center_y) = parse_pair(parsed.required("center"), "center");
  if (have_radii) std::tie(p.inner_radius, p.outer_radius) = parse_pair(parsed.required("radii"), "radii");
  try {
    p.validate();
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
  return p;
}

int run_unwrap(const std::vector<std::string>& args) {
  cli::ArgParser parsed(args, {"in", "out", "center", "radii", "width", "height", "first-column-deg", "threads"},
                        {"clockwise", "inner-at-top"});
  if (!parsed.positionals().empty()) throw UsageError("unexpected argument '" + parsed.positionals()[0] + "'");
  cli::apply_threads(parsed);
  const fs::path in = parsed.required("in"), out = parsed.required("out");
  if (!fs::is_directory(in)) {
    const Image omni = read_image(in.string());
    const UnwrapParams p = resolve_params(parsed, omni, true);
    write_image(out.string(), unwrap(omni, p));
    std::printf("wrote %s (%dx%d)\n", out.string().c_str(), p.width, p.height);
    return 0;
  }
  // Batch: every image of the folder (not recursive), one map built from the first image's size; the circle
  // is estimated once, on the first image (one camera, one mirror).
  std::vector<fs::path> files;
  for (const auto& f : fs::directory_iterator(in))
    if (f.is_regular_file() && is_image_file(f.path().string())) files.push_back(f.path());
  std::sort(files.begin(), files.end());
  if (files.empty()) throw std::runtime_error("no .jpeg/.jpg/.png images in '" + in.string() + "'");
  fs::create_directories(out);
  const Image first = read_image(files[0].string());
  const UnwrapParams p = resolve_params(parsed, first, true);
  const UnwrapMap map(p, first.width, first.height);
  const auto start = std::chrono::steady_clock::now();
  std::string first_error;
#pragma omp parallel for schedule(dynamic) num_threads(num_threads())
  for (size_t i = 0; i < files.size(); ++i) {
    try {
      const Image omni = read_image(files[i].string());
      write_image((out / files[i].filename()).string(), map.apply(omni));
    } catch (const std::exception& e) {
#pragma omp critical(unwrap_error)
      if (first_error.empty()) first_error = e.what();
    }
  }
  if (!first_error.empty()) throw std::runtime_error(first_error);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("unwrapped %zu images into %s (%dx%d) in %.2f s with %d threads\n", files.size(), out.string().c_str(),
              p.width, p.height, secs, num_threads());
  return 0;
}

const cli::Command kUnwrap{
    {"unwrap", "unwrap omnidirectional images into panoramas (one file or a folder)",
     "usage: omniloc unwrap --in OMNI --out PANO [--center X,Y --radii R0,R1] [--width 512 --height 128]\n"
     "                      [--first-column-deg A] [--clockwise] [--inner-at-top] [--threads N]\n"
     "       omniloc unwrap --in DIR --out DIR ...     (every .jpeg/.jpg/.png of DIR, same names)\n"
     "  Pixel (i,j) has its centre at (i,j). Column u looks at angle A + 360 u / width degrees from the +x axis,\n"
     "  counterclockwise on screen unless --clockwise; row 0 is the outer radius unless --inner-at-top.\n"
     "  Without --center/--radii the mirror circle is estimated from the (first) image (docs/unwrap.md).",
     run_unwrap}};

}  // namespace
