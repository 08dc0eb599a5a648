// `omniloc augment`: build TrainingDA/DA1..DA6 from a baseline training set (imaging/augment.h), or draw the
// preview sheet of every effect on one image.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <numbers>
#include <set>
#include <stdexcept>

#include "engine/threading.h"
#include "imaging/augment.h"
#include "imaging/augment_sheet.h"
#include "localization/dataset.h"
#include "tools/cli.h"

namespace {

namespace fs = std::filesystem;
using namespace omniloc;
using omniloc::cli::UsageError;

struct Job {
  std::string room, source;  // room folder name, image path
};

// "DA4", "4", "da1,DA6" -> the effects.
std::vector<augment::Effect> parse_only(const std::string& text) {
  std::vector<augment::Effect> out;
  size_t pos = 0;
  while (pos <= text.size()) {
    const size_t comma = std::min(text.find(',', pos), text.size());
    std::string item = text.substr(pos, comma - pos);
    if (item.size() > 2 && (item[0] == 'D' || item[0] == 'd') && (item[1] == 'A' || item[1] == 'a')) item = item.substr(2);
    if (item.size() != 1 || item[0] < '1' || item[0] > '6')
      throw UsageError("--only takes DA1..DA6 (comma-separated), got '" + text + "'");
    const auto e = static_cast<augment::Effect>(item[0] - '0');
    if (std::find(out.begin(), out.end(), e) == out.end()) out.push_back(e);
    pos = comma + 1;
  }
  return out;
}

// The copy's file name: the pose part is kept as written (so x, y parse to the very same numbers), the tag
// goes after the heading as `__<tag>`, and a rotation rewrites the heading by the turn.
std::string copy_name(const fs::path& source, const augment::AugmentedCopy& copy) {
  const std::string stem = source.stem().string(), ext = source.extension().string();
  if (copy.heading_change_rad != 0) {
    const auto pose = try_parse_pose_filename(source.filename().string());
    const size_t a = stem.rfind("_a");
    if (pose && a != std::string::npos) {
      const char* begin = stem.c_str() + a + 2;
      char* end = nullptr;
      std::strtod(begin, &end);
      const std::string rest(end);  // an existing tag, if any
      const double h = pose->heading + copy.heading_change_rad;
      char buf[32];
      std::snprintf(buf, sizeof buf, "%.6f", std::atan2(std::sin(h), std::cos(h)));
      return stem.substr(0, a + 2) + buf + rest + "__" + copy.tag + ext;
    }
  }
  return stem + "__" + copy.tag + ext;
}

void write_copy(const std::string& path, const Image& image, int quality) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  if (ext == ".png") write_png(path, image);
  else write_jpeg(path, image, quality);
}

int run_preview(const cli::ArgParser& parsed, const augment::AugmentOptions& options, uint64_t seed) {
  const std::string in = parsed.required("preview"), out = parsed.required("out");
  const Image pano = read_image(in);
  std::vector<augment::SheetCell> cells;
  const Image sheet = augment::make_preview_sheet(pano, options, seed, {}, &cells);
  write_image(out, sheet);
  for (const auto& c : cells) std::printf("row %d col %d: %s\n", c.row, c.column, c.label.c_str());
  std::printf("wrote %s (%dx%d, %zu cells)\n", out.c_str(), sheet.width, sheet.height, cells.size());
  return 0;
}

int run_augment(const std::vector<std::string>& args) {
  cli::ArgParser parsed(args, {"in", "out", "seed", "rotations", "only", "threads", "quality", "preview"}, {});
  if (!parsed.positionals().empty()) throw UsageError("unexpected argument '" + parsed.positionals()[0] + "'");
  cli::apply_threads(parsed);
  augment::AugmentOptions options;
  options.rotations = parsed.get_int("rotations", 35);
  if (options.rotations < 1 || options.rotations > 35) throw UsageError("--rotations must be 1..35 (35 or 30)");
  const uint64_t seed = static_cast<uint64_t>(parsed.get_int64("seed", 1));
  const int quality = parsed.get_int("quality", 95);
  if (quality < 1 || quality > 100) throw UsageError("--quality must be 1..100");
  if (parsed.has("preview")) return run_preview(parsed, options, seed);

  const fs::path in = parsed.required("in"), out = parsed.required("out");
  const std::vector<augment::Effect> effects =
      parsed.has("only") ? parse_only(parsed.required("only"))
                         : std::vector<augment::Effect>(std::begin(augment::kAllEffects), std::end(augment::kAllEffects));
  if (!fs::is_directory(in)) throw std::runtime_error("--in '" + in.string() + "' is not a folder");
  // One folder per room, images inside; sorted so the run is the same whatever the file system's order.
  std::vector<Job> jobs;
  std::set<std::string> rooms;
  for (const auto& room : fs::directory_iterator(in)) {
    if (!room.is_directory()) continue;
    rooms.insert(room.path().filename().string());
    for (const auto& f : fs::directory_iterator(room.path()))
      if (f.is_regular_file() && is_image_file(f.path().string()))
        jobs.push_back({room.path().filename().string(), f.path().string()});
  }
  std::sort(jobs.begin(), jobs.end(), [](const Job& a, const Job& b) { return a.source < b.source; });
  if (jobs.empty()) throw std::runtime_error("no images in room folders under '" + in.string() + "'");
  for (augment::Effect e : effects)
    for (const auto& room : rooms) fs::create_directories(out / ("DA" + std::to_string(augment::effect_dataset_index(e))) / room);

  const auto start = std::chrono::steady_clock::now();
  std::string first_error;
  std::vector<size_t> written(7, 0);
#pragma omp parallel for schedule(dynamic) num_threads(num_threads())
  for (size_t i = 0; i < jobs.size(); ++i) {
    try {
      const Job& job = jobs[i];
      const Image image = read_image(job.source);
      const fs::path src(job.source);
      const uint64_t s = augment::image_seed(seed, job.room + "/" + src.filename().string());
      for (augment::Effect e : effects) {
        const fs::path dir = out / ("DA" + std::to_string(augment::effect_dataset_index(e))) / job.room;
        // The original goes in byte for byte: no second JPEG generation.
        fs::copy_file(src, dir / src.filename(), fs::copy_options::overwrite_existing);
        size_t n = 1;
        for (const auto& copy : augment::make_copies(image, e, options, s)) {
          write_copy((dir / copy_name(src, copy)).string(), copy.image, quality);
          ++n;
        }
#pragma omp atomic
        written[augment::effect_dataset_index(e)] += n;
      }
    } catch (const std::exception& ex) {
#pragma omp critical(augment_error)
      if (first_error.empty()) first_error = ex.what();
    }
  }
  if (!first_error.empty()) throw std::runtime_error(first_error);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  for (augment::Effect e : effects) {
    const int k = augment::effect_dataset_index(e);
    std::printf("DA%d %-20s %zu images (%zu originals x %d)\n", k, augment::effect_name(e), written[k], jobs.size(),
                1 + augment::copies_per_image(e, options));
  }
  std::printf("wrote %s from %zu images in %zu rooms in %.1f s with %d threads\n", out.string().c_str(), jobs.size(),
              rooms.size(), secs, num_threads());
  return 0;
}

const cli::Command kAugment{
    {"augment", "write the six augmented training sets DA1..DA6 (or a preview sheet of the effects)",
     "usage: omniloc augment --in ROOT/TrainingBaseline --out ROOT/TrainingDA [--seed S] [--rotations 35|30]\n"
     "                       [--only DA4[,DA6...]] [--quality Q] [--threads N]\n"
     "       omniloc augment --preview IMAGE --out sheet.png [--seed S]\n"
     "  DAk/<room>/ holds each original plus its effect copies, named <original stem>__<tag>.<ext>\n"
     "  (e.g. t1.0_x-1.5_y2.0_a0.1__spot160.jpeg); rotated copies also get the turned heading.\n"
     "  DA1 spotlights x6, DA2 shadows x6, DA3 brightness/darkness x7, DA4 contrast x6, DA5 saturation x6,\n"
     "  DA6 rotations x(1 + --rotations). Deterministic for a seed whatever the thread count.\n"
     "  Parameters: docs/augmentation.md. --quality: JPEG quality of the copies (default 95).",
     run_augment}};

}  // namespace
