// Writing the synthetic building's sequences, and the floor-plan picture.
#include "localization/synth/synth.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <stdexcept>

#include "localization/dataset.h"
#include "localization/synth/textures.h"

namespace omniloc::synth {

namespace fs = std::filesystem;

std::vector<SequenceSpec> default_sequences(const SynthOptions& o) {
  // Steps: the training run every 7 cm (about three frames per 0.2 m map spacing, so a validation frame sits
  // between kept ones), the test runs a little sparser; --small keeps the structure with fewer frames (use a
  // map spacing of about 0.5 m on it).
  const double train_step = o.small ? 0.2 : 0.07;
  const double test_step = o.small ? 0.5 : 0.075;
  auto traj = [&](double step, double wander, uint64_t k) {
    TrajectoryOptions t;
    t.step = step;
    t.room_loops = !o.small;
    t.lateral_amplitude = wander;
    t.seed = hash64(o.seed, k);
    t.start_time = 1152904000.0 + 86400.0 * static_cast<double>(k);
    return t;
  };
  return {{"seq1_cloudy1", Condition::Cloudy, traj(train_step, 0.0, 1)},
          {"seq1_cloudy2", Condition::Cloudy, traj(test_step, 0.12, 2)},
          {"seq1_night1", Condition::Night, traj(test_step * 0.95, 0.12, 3)},
          {"seq1_sunny1", Condition::Sunny, traj(test_step * 1.05, 0.12, 4)}};
}

std::vector<SynthSequenceResult> generate_synthetic_building(const SynthOptions& o) {
  if (o.out_dir.empty()) throw std::invalid_argument("synth: no output folder given");
  const Building building = make_freiburg_like_building(o.seed);
  const PanoramaCamera pano_cam;
  const OmniCamera omni_cam;
  std::vector<SynthSequenceResult> results;
  std::vector<std::vector<TrajectoryPose>> trajectories;
  fs::create_directories(o.out_dir);

  for (const auto& spec : default_sequences(o)) {
    const auto poses = make_trajectory(building, spec.trajectory);
    const fs::path dir = fs::path(o.out_dir) / spec.name;
    fs::create_directories(dir / "omni_cam");
    fs::create_directories(dir / "localization");
    if (o.write_panoramas) fs::create_directories(dir / "pano");
    const LightingModel lighting = lighting_for(spec.condition);
    const Renderer renderer(building, lighting, pano_cam, o.seed);
    const OmniProjector projector(omni_cam, pano_cam.width, pano_cam.height);

    std::vector<std::string> names(poses.size());
    for (size_t i = 0; i < poses.size(); ++i)
      names[i] = pose_filename({poses[i].time, poses[i].x, poses[i].y, poses[i].heading});
    uint64_t name_hash = 1469598103934665603ull;  // FNV-1a: the same on every platform
    for (char ch : spec.name) name_hash = (name_hash ^ static_cast<uint8_t>(ch)) * 1099511628211ull;
    const uint64_t seq_key = hash64(o.seed, name_hash);
    std::string first_error;
#pragma omp parallel for schedule(dynamic, 2)
    for (long i = 0; i < static_cast<long>(poses.size()); ++i) {
      try {
        const auto& p = poses[static_cast<size_t>(i)];
        const Image pano = renderer.render(p.x, p.y, p.heading);
        if (o.write_panoramas) write_jpeg((dir / "pano" / names[static_cast<size_t>(i)]).string(), pano, 95);
        const Image omni = projector.project(pano, hash64(seq_key, static_cast<uint64_t>(i)), lighting.noise_sigma);
        write_jpeg((dir / "omni_cam" / names[static_cast<size_t>(i)]).string(), omni, o.jpeg_quality);
      } catch (const std::exception& e) {
#pragma omp critical
        if (first_error.empty()) first_error = e.what();
      }
    }
    if (!first_error.empty()) throw std::runtime_error("synth: " + spec.name + ": " + first_error);

    std::ofstream places(dir / "localization" / "places.lst");
    SynthSequenceResult res;
    res.name = spec.name;
    res.frames = poses.size();
    res.frames_per_room.assign(building.rooms.size(), 0);
    for (size_t i = 0; i < poses.size(); ++i) {
      places << names[i] << " " << building.rooms[static_cast<size_t>(poses[i].room)].name << "\n";
      ++res.frames_per_room[static_cast<size_t>(poses[i].room)];
      if (i > 0) res.path_length_m += std::hypot(poses[i].x - poses[i - 1].x, poses[i].y - poses[i - 1].y);
    }
    if (!places) throw std::runtime_error("synth: cannot write " + (dir / "localization" / "places.lst").string());
    write_camera_json(dir.string(), geometry_of(omni_cam, pano_cam.width));
    results.push_back(res);
    trajectories.push_back(poses);
  }
  write_png((fs::path(o.out_dir) / "floor_plan.png").string(), draw_floor_plan(building, trajectories));
  return results;
}

Image draw_floor_plan(const Building& b, const std::vector<std::vector<TrajectoryPose>>& trajectories,
                      int ppm) {
  const int margin = 20;
  const int W = static_cast<int>((b.bounds.x1 - b.bounds.x0) * ppm) + 2 * margin;
  const int H = static_cast<int>((b.bounds.y1 - b.bounds.y0) * ppm) + 2 * margin;
  Image img = Image::blank(W, H, 3, 255);
  auto px = [&](double x) { return static_cast<int>(std::lround((x - b.bounds.x0) * ppm)) + margin; };
  auto py = [&](double y) { return static_cast<int>(std::lround((b.bounds.y1 - y) * ppm)) + margin; };  // north up
  auto put = [&](int x, int y, Rgb c) {
    if (x < 0 || y < 0 || x >= W || y >= H) return;
    uint8_t* p = img.at(x, y);
    p[0] = static_cast<uint8_t>(std::clamp(c.r, 0.0f, 1.0f) * 255);
    p[1] = static_cast<uint8_t>(std::clamp(c.g, 0.0f, 1.0f) * 255);
    p[2] = static_cast<uint8_t>(std::clamp(c.b, 0.0f, 1.0f) * 255);
  };
  auto fill = [&](const Rect& r, Rgb c) {
    for (int y = py(r.y1); y < py(r.y0); ++y)
      for (int x = px(r.x0); x < px(r.x1); ++x) put(x, y, c);
  };
  auto line = [&](double x0, double y0, double x1, double y1, Rgb c, int thick) {
    const double len = std::hypot(x1 - x0, y1 - y0) * ppm;
    const int n = std::max(1, static_cast<int>(len * 2));
    for (int i = 0; i <= n; ++i) {
      const double f = static_cast<double>(i) / n;
      const int cx = px(x0 + (x1 - x0) * f), cy = py(y0 + (y1 - y0) * f);
      for (int dy = -thick / 2; dy <= thick / 2; ++dy)
        for (int dx = -thick / 2; dx <= thick / 2; ++dx) put(cx + dx, cy + dy, c);
    }
  };
  for (const auto& room : b.rooms) {
    const Rgb f = room.style.floor;
    fill(room.rect, {0.55f + 0.45f * f.r, 0.55f + 0.45f * f.g, 0.55f + 0.45f * f.b});
  }
  for (const auto& box : b.boxes) fill(box.rect, {0.55f, 0.40f, 0.25f});
  for (const auto& w : b.walls) {
    line(w.a.x, w.a.y, w.b.x, w.b.y, w.z0 > 0.5 ? Rgb{0.7f, 0.7f, 0.7f} : Rgb{0, 0, 0}, 3);
    const double ex = w.b.x - w.a.x, ey = w.b.y - w.a.y, len = std::hypot(ex, ey);
    for (const auto& win : w.windows)
      line(w.a.x + ex * win.u0 / len, w.a.y + ey * win.u0 / len, w.a.x + ex * win.u1 / len,
           w.a.y + ey * win.u1 / len, {0.1f, 0.8f, 0.95f}, 5);
  }
  for (const auto& l : b.lamps) fill({l.position.x - 0.1, l.position.y - 0.1, l.position.x + 0.1, l.position.y + 0.1},
                                     {0.95f, 0.85f, 0.1f});
  const Rgb colors[] = {{0.85f, 0.1f, 0.1f}, {0.1f, 0.3f, 0.9f}, {0.3f, 0.3f, 0.3f}, {0.95f, 0.55f, 0.0f}};
  for (size_t k = 0; k < trajectories.size(); ++k) {
    const auto& t = trajectories[k];
    for (size_t i = 1; i < t.size(); ++i) line(t[i - 1].x, t[i - 1].y, t[i].x, t[i].y, colors[k % 4], 1);
  }
  return img;
}

}  // namespace omniloc::synth
