// Building the prepared layout from raw COLD sequences.
#include "localization/prepare.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <memory>
#include <set>
#include <stdexcept>

#include "imaging/image.h"

namespace omniloc {

namespace fs = std::filesystem;

SpacingSelection select_by_spacing(const std::vector<Pose>& t, double spacing) {
  if (!(spacing > 0) || !std::isfinite(spacing))
    throw std::invalid_argument("spacing must be a positive number of metres");
  SpacingSelection sel;
  if (t.empty()) return sel;
  auto dist = [](double ax, double ay, double bx, double by) { return std::hypot(ax - bx, ay - by); };
  sel.train.push_back(0);
  for (size_t i = 1; i < t.size(); ++i) {
    const Pose& last = t[sel.train.back()];
    if (dist(t[i].x, t[i].y, last.x, last.y) >= spacing) sel.train.push_back(i);
  }
  // Between each pair of consecutive kept frames, the frame nearest their midpoint.
  for (size_t k = 0; k + 1 < sel.train.size(); ++k) {
    const size_t a = sel.train[k], b = sel.train[k + 1];
    const double mx = (t[a].x + t[b].x) / 2, my = (t[a].y + t[b].y) / 2;
    size_t best = 0;
    double best_d = std::numeric_limits<double>::infinity();
    for (size_t j = a + 1; j < b; ++j) {
      const double d = dist(t[j].x, t[j].y, mx, my);
      if (d < best_d) {
        best_d = d;
        best = j;
      }
    }
    if (best_d < std::numeric_limits<double>::infinity()) sel.validation.push_back(best);
  }
  return sel;
}

UnwrapParams unwrap_params_for(const ColdSequence& seq, const PrepareOptions& o, std::string* source) {
  UnwrapParams p;
  p.width = o.panorama_width;
  p.height = o.panorama_height;
  const auto camera = read_camera_json(seq.dir);
  if (camera) {  // the orientation too: where column 0 looks, which way the columns turn
    p.first_column_deg = camera->first_column_deg;
    p.clockwise = camera->clockwise;
    p.outer_radius_at_top = camera->outer_radius_at_top;
  }
  const bool given = o.center_x && o.center_y && o.inner_radius && o.outer_radius;
  if (given) {
    p.center_x = *o.center_x;
    p.center_y = *o.center_y;
    p.inner_radius = *o.inner_radius;
    p.outer_radius = *o.outer_radius;
    if (source) *source = "command line";
  } else if (camera && !o.estimate_circle) {
    p.center_x = camera->center_x;
    p.center_y = camera->center_y;
    p.inner_radius = camera->inner_radius;
    p.outer_radius = camera->outer_radius;
    if (source) *source = "camera.json";
  } else {
    if (seq.frames.empty()) throw DatasetError("sequence '" + seq.dir + "' has no images to estimate the mirror from");
    // The per-pixel maximum of a dozen frames spread over the run: one dark frame (a night corridor, whose
    // ceiling fills the mirror's rim) can hide the disc's edge, their maximum rarely does.
    Image composite;
    const size_t n = std::min<size_t>(12, seq.frames.size());
    for (size_t k = 0; k < n; ++k) {
      const Image img = read_image(seq.frames[k * seq.frames.size() / n].image_path);
      if (composite.pixels.empty()) {
        composite = img;
      } else if (img.width == composite.width && img.height == composite.height && img.channels == composite.channels) {
        for (size_t i = 0; i < img.pixels.size(); ++i) composite.pixels[i] = std::max(composite.pixels[i], img.pixels[i]);
      } else {
        throw DatasetError("sequence '" + seq.dir + "': images of different sizes (" +
                           seq.frames[k * seq.frames.size() / n].image_path + ")");
      }
    }
    const MirrorCircle c = estimate_mirror_circle(composite);
    p.center_x = c.center_x;
    p.center_y = c.center_y;
    p.inner_radius = c.inner_radius;
    p.outer_radius = c.outer_radius;
    if (source) *source = "estimated";
  }
  p.validate();
  return p;
}

namespace {

struct Job {
  const ColdFrame* frame;
  const UnwrapMap* map;
  std::string out_path;
};

void prepare_split_folder(const fs::path& dir, bool overwrite) {
  std::error_code ec;
  if (fs::exists(dir, ec)) {
    if (!fs::is_empty(dir, ec) && !overwrite)
      throw DatasetError("'" + dir.string() + "' already exists and is not empty (use --overwrite to replace it)");
    fs::remove_all(dir);
  }
  fs::create_directories(dir);
}

}  // namespace

PrepareReport prepare_dataset(const PrepareOptions& o) {
  if (o.out_root.empty()) throw std::invalid_argument("prepare: no output folder");
  if (o.test_sequences.empty()) throw std::invalid_argument("prepare: no test sequence");
  PrepareReport report;

  std::vector<ColdSequence> sequences;
  sequences.push_back(load_cold_sequence(o.train_sequence));
  std::vector<Condition> conditions;
  for (const auto& s : o.test_sequences) {
    conditions.push_back(condition_from_sequence_name(s));
    sequences.push_back(load_cold_sequence(s));
  }
  std::set<std::string> train_rooms;
  for (const auto& f : sequences.front().frames) train_rooms.insert(f.room);
  for (size_t s = 1; s < sequences.size(); ++s)
    for (const auto& f : sequences[s].frames)
      if (!train_rooms.count(f.room))
        throw DatasetError("test sequence '" + sequences[s].dir + "' has room '" + f.room +
                           "', which the training sequence never visits");

  // One lookup map per sequence (they may differ: COLD's camera was re-mounted between runs).
  std::vector<std::unique_ptr<UnwrapMap>> maps;
  for (const auto& seq : sequences) {
    std::string source;
    const UnwrapParams p = unwrap_params_for(seq, o, &source);
    const Image first = read_image(seq.frames.front().image_path);
    maps.push_back(std::make_unique<UnwrapMap>(p, first.width, first.height));
    report.unwrap_used[seq.dir] = p;
    report.unwrap_source[seq.dir] = source;
  }

  // The jobs: training and validation from the training run, every frame of each test run.
  const fs::path root(o.out_root);
  std::vector<Job> jobs;
  std::map<std::string, PrepareSplitCount> counts;
  std::vector<std::string> split_order = {"TrainingBaseline", "Validation"};
  auto add = [&](const std::string& split, const ColdFrame& f, const UnwrapMap* map) {
    const fs::path out = root / split / f.room / fs::path(f.image_path).filename();
    jobs.push_back({&f, map, out.string()});
    auto& c = counts[split];
    c.split = split;
    ++c.per_room[f.room];
    ++c.total;
  };
  {
    const auto& train = sequences.front();
    std::vector<Pose> poses;
    for (const auto& f : train.frames) poses.push_back(f.pose);
    const SpacingSelection sel = select_by_spacing(poses, o.spacing);
    for (size_t i : sel.train) add("TrainingBaseline", train.frames[i], maps.front().get());
    for (size_t i : sel.validation) add("Validation", train.frames[i], maps.front().get());
  }
  for (size_t s = 1; s < sequences.size(); ++s) {
    const std::string split = test_split_name(conditions[s - 1]);
    if (std::find(split_order.begin(), split_order.end(), split) == split_order.end()) split_order.push_back(split);
    for (const auto& f : sequences[s].frames) add(split, f, maps[s].get());
  }
  std::set<std::string> outputs;
  for (const auto& j : jobs)
    if (!outputs.insert(j.out_path).second)
      throw DatasetError("two frames would both be written to '" + j.out_path +
                         "' (the same file name in two test sequences of one condition)");

  for (const auto& split : split_order) {
    prepare_split_folder(root / split, o.overwrite);
    for (const auto& [room, n] : counts[split].per_room) fs::create_directories(root / split / room);
  }
  std::string first_error;
#pragma omp parallel for schedule(dynamic, 4)
  for (long i = 0; i < static_cast<long>(jobs.size()); ++i) {
    try {
      const Job& j = jobs[static_cast<size_t>(i)];
      const Image omni = read_image(j.frame->image_path);
      write_image(j.out_path, j.map->apply(omni));
    } catch (const std::exception& e) {
#pragma omp critical
      if (first_error.empty()) first_error = e.what();
    }
  }
  if (!first_error.empty()) throw std::runtime_error("prepare: " + first_error);
  for (const auto& split : split_order) report.splits.push_back(counts[split]);
  return report;
}

}  // namespace omniloc
