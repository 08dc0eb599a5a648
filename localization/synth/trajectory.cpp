// The robot's tour of the synthetic building.
#include "localization/synth/trajectory.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

#include "localization/synth/textures.h"

namespace omniloc::synth {

namespace {

struct LoopInset {
  double x0, y0, x1, y1;  // how far the loop stays from each wall of the room
};

// Per room (label order): clear of the furniture along the walls (building.cpp places it).
const LoopInset kInsets[] = {
    {1.25, 1.25, 1.25, 1.25},  // 1PO-A
    {1.25, 1.25, 1.25, 1.25},  // 2PO1-A
    {1.25, 1.25, 1.25, 1.25},  // 2PO2-A
    {0, 0, 0, 0},              // CR-A (walked along, no loop)
    {1.25, 1.25, 1.25, 1.25},  // KT-A
    {1.25, 1.25, 1.25, 1.25},  // LO-A
    {1.25, 1.25, 1.25, 1.25},  // PA-A
    {0.8, 1.25, 1.8, 1.25},    // ST-A: the stairs take the east side
    {1.25, 1.6, 1.25, 1.25},   // TL-A: the cubicles take the south side
};

}  // namespace

std::vector<Vec2> tour_waypoints(const Building& b, bool room_loops) {
  const int corridor = 3;
  std::vector<int> order;
  for (int r = 0; r < static_cast<int>(b.rooms.size()); ++r)
    if (r != corridor) order.push_back(r);
  std::sort(order.begin(), order.end(), [&](int p, int q) { return b.door_of(p).x < b.door_of(q).x; });

  const double corridor_y = 0.0;
  std::vector<Vec2> pts = {b.door_of(corridor)};
  for (int r : order) {
    const Rect& rect = b.rooms[static_cast<size_t>(r)].rect;
    const Vec2 door = b.door_of(r);
    const double into = rect.y0 >= door.y - 1e-9 ? 1.0 : -1.0;  // +1: the room lies north of its door
    const LoopInset in = kInsets[r];
    const double lx0 = rect.x0 + in.x0, lx1 = rect.x1 - in.x1, ly0 = rect.y0 + in.y0, ly1 = rect.y1 - in.y1;
    const double edge_y = into > 0 ? ly0 : ly1;
    pts.push_back({door.x, corridor_y});
    pts.push_back({door.x, door.y});
    pts.push_back({door.x, edge_y});
    if (room_loops) {
      const Vec2 entry{std::clamp(door.x, lx0, lx1), edge_y};
      if (std::fabs(entry.x - door.x) > 1e-9) pts.push_back(entry);
      // Round the loop: along the near edge to the east, the far edge back west, and home.
      const double far_y = into > 0 ? ly1 : ly0;
      pts.push_back({lx1, edge_y});
      pts.push_back({lx1, far_y});
      pts.push_back({lx0, far_y});
      pts.push_back({lx0, edge_y});
      pts.push_back(entry);
      if (std::fabs(entry.x - door.x) > 1e-9) pts.push_back({door.x, edge_y});
    }
    pts.push_back({door.x, door.y});
    pts.push_back({door.x, corridor_y});
  }
  pts.push_back({b.rooms[static_cast<size_t>(corridor)].rect.x1 - 0.7, corridor_y});
  // Drop repeated points (a zero-length leg has no direction).
  std::vector<Vec2> out;
  for (const auto& p : pts)
    if (out.empty() || std::hypot(p.x - out.back().x, p.y - out.back().y) > 1e-6) out.push_back(p);
  return out;
}

std::vector<TrajectoryPose> make_trajectory(const Building& b, const TrajectoryOptions& opt) {
  if (!(opt.step > 0.005)) throw std::invalid_argument("trajectory step must be > 5 mm");
  const auto pts = tour_waypoints(b, opt.room_loops);
  // Arc-length sampling of the polyline.
  struct Sample {
    double x, y, dx, dy, s;
  };
  std::vector<Sample> samples;
  double s_total = 0, next = 0;
  for (size_t i = 0; i + 1 < pts.size(); ++i) {
    const double ex = pts[i + 1].x - pts[i].x, ey = pts[i + 1].y - pts[i].y, len = std::hypot(ex, ey);
    while (next <= s_total + len) {
      const double f = (next - s_total) / len;
      samples.push_back({pts[i].x + ex * f, pts[i].y + ey * f, ex / len, ey / len, next});
      next += opt.step;
    }
    s_total += len;
  }
  const double two_pi = 2 * std::numbers::pi;
  const double ph1 = two_pi * hash01(opt.seed, 1), ph2 = two_pi * hash01(opt.seed, 2);
  std::vector<TrajectoryPose> poses;
  poses.reserve(samples.size());
  double t = opt.start_time + 1000.0 * hash01(opt.seed, 3);
  for (size_t i = 0; i < samples.size(); ++i) {
    const Sample& sm = samples[i];
    // The heading: the mean travel direction over +-3 samples, which rounds the corners as a robot turning
    // on the spot does over a few frames (at a U-turn the mean vanishes: keep the raw direction).
    double hx = 0, hy = 0;
    for (int k = -3; k <= 3; ++k) {
      const size_t j = static_cast<size_t>(std::clamp<long>(static_cast<long>(i) + k, 0, static_cast<long>(samples.size()) - 1));
      hx += samples[j].dx;
      hy += samples[j].dy;
    }
    if (std::hypot(hx, hy) < 1.0) {
      hx = sm.dx;
      hy = sm.dy;
    }
    // The wander is a smooth offset in the building's frame (not across the path, whose sideways direction
    // flips at a U-turn), so consecutive poses stay about a step apart.
    const double a = opt.lateral_amplitude;
    const double wx = a * (0.6 * std::sin(two_pi * sm.s / 7.3 + ph1) + 0.4 * std::sin(two_pi * sm.s / 2.9 + ph2));
    const double wy = a * (0.6 * std::sin(two_pi * sm.s / 6.1 + ph2) + 0.4 * std::sin(two_pi * sm.s / 3.7 + ph1));
    TrajectoryPose p;
    p.x = sm.x + wx;
    p.y = sm.y + wy;
    p.heading = std::atan2(hy, hx);
    p.time = t;
    p.room = b.room_at(p.x, p.y);
    if (p.room < 0) throw std::logic_error("synthetic trajectory left the building (a plan bug)");
    poses.push_back(p);
    t += opt.step / opt.speed * (0.9 + 0.2 * hash01(opt.seed, 4, i));
  }
  return poses;
}

double min_clearance(const Building& b, const std::vector<TrajectoryPose>& poses) {
  double best = std::numeric_limits<double>::infinity();
  for (const auto& p : poses) {
    for (const auto& box : b.boxes) {
      const double dx = std::max({box.rect.x0 - p.x, 0.0, p.x - box.rect.x1});
      const double dy = std::max({box.rect.y0 - p.y, 0.0, p.y - box.rect.y1});
      best = std::min(best, std::hypot(dx, dy));
    }
    for (const auto& w : b.walls) {
      if (w.z0 > 0.5) continue;  // a lintel: the robot passes under it
      const double ex = w.b.x - w.a.x, ey = w.b.y - w.a.y, len2 = ex * ex + ey * ey;
      const double f = std::clamp(((p.x - w.a.x) * ex + (p.y - w.a.y) * ey) / len2, 0.0, 1.0);
      best = std::min(best, std::hypot(p.x - (w.a.x + ex * f), p.y - (w.a.y + ey * f)));
    }
  }
  return best;
}

}  // namespace omniloc::synth
