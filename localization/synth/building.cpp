// The floor plan of the synthetic building (docs/synthetic_building.md has the picture).
//
//   y=6  +--------+---------+---------+-----------------+--------+
//        | 1PO-A  | 2PO1-A  | 2PO2-A  |      LO-A       |  PA-A  |   north: offices, windows on y=6
//   y=1  +--d-----+---d-----+---d-----+----d------------+ open   +
//        |                        CR-A  (corridor)                |
//   y=-1 +---d------+---d---+---d-----+-------------------------+   corridor windows on y=-1, x>0
//        |  KT-A    |  ST-A  | TL-A   |                              south: kitchen, stairs, toilet
//   y=-5 +----------+--------+--------+
//       x=-12     -7      -3.5       0                              12
#include "localization/synth/building.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

#include "engine/random.h"

namespace omniloc::synth {

int Building::room_at(double x, double y) const {
  for (size_t i = 0; i < rooms.size(); ++i)
    if (rooms[i].rect.contains(x, y)) return static_cast<int>(i);
  return -1;
}

namespace {

struct Opening {
  double u_center, width, lintel;  // along the wall; lintel = height of the opening's top
};

class PlanBuilder {
 public:
  explicit PlanBuilder(Building& b) : b_(b) {}

  // A wall from a to b with doorways: solid pieces between the openings, lintels above them.
  void wall(Vec2 a, Vec2 c, std::vector<Opening> openings = {}, bool outer = false,
            std::vector<Window> windows = {}) {
    std::sort(openings.begin(), openings.end(),
              [](const Opening& p, const Opening& q) { return p.u_center < q.u_center; });
    const double len = std::hypot(c.x - a.x, c.y - a.y);
    auto at = [&](double u) { return Vec2{a.x + (c.x - a.x) * u / len, a.y + (c.y - a.y) * u / len}; };
    double u = 0;
    for (const auto& o : openings) {
      const double u0 = o.u_center - o.width / 2, u1 = o.u_center + o.width / 2;
      if (u0 > u) add(at(u), at(u0), 0, b_.ceiling_height, outer, windows, u);
      add(at(u0), at(u1), o.lintel, b_.ceiling_height, outer, {}, u0);
      u = u1;
    }
    if (u < len) add(at(u), c, 0, b_.ceiling_height, outer, windows, u);
  }

  // Windows given in world coordinates along the wall's axis (x for a horizontal wall, y for a vertical one).
  void outer_wall(Vec2 a, Vec2 c, const std::vector<std::array<double, 4>>& world_windows) {
    std::vector<Window> ws;
    const bool horizontal = a.y == c.y;
    for (const auto& w : world_windows) {
      const double s0 = horizontal ? a.x : a.y, dir = horizontal ? (c.x > a.x ? 1 : -1) : (c.y > a.y ? 1 : -1);
      double u0 = (w[0] - s0) * dir, u1 = (w[1] - s0) * dir;
      if (u0 > u1) std::swap(u0, u1);
      ws.push_back({u0, u1, w[2], w[3]});
    }
    wall(a, c, {}, true, ws);
  }

 private:
  // One solid segment; windows are re-expressed relative to its own start (it begins at u_offset of the wall).
  void add(Vec2 a, Vec2 c, double z0, double z1, bool outer, const std::vector<Window>& windows, double u_offset) {
    Wall w{a, c, z0, z1, outer, {}};
    const double len = std::hypot(c.x - a.x, c.y - a.y);
    for (const auto& win : windows) {
      const double u0 = win.u0 - u_offset, u1 = win.u1 - u_offset;
      if (u1 > 0 && u0 < len) w.windows.push_back({std::max(0.0, u0), std::min(len, u1), win.z0, win.z1});
    }
    b_.walls.push_back(w);
  }
  Building& b_;
};

Rgb jitter(Rgb c, Rng& rng, float amount = 0.03f) {
  auto j = [&](float v) { return std::clamp(v + rng.uniform(-amount, amount), 0.02f, 0.98f); };
  return {j(c.r), j(c.g), j(c.b)};
}

}  // namespace

Building make_freiburg_like_building(uint64_t seed) {
  Building b;
  Rng rng(seed ^ 0xb01d1e5ull);
  const double H = b.ceiling_height, door = b.door_height;

  // Rooms in label order (sorted names). Each style differs in wall paint, floor and furniture so the room is
  // learnable from colour alone, as Freiburg's offices, kitchen and stairwell are.
  struct Spec {
    const char* name;
    const char* description;
    Rect rect;
    RoomStyle style;
  };
  const Spec specs[] = {
      {"1PO-A", "one-person office", {-12, 1, -8.5, 6},
       {{0.85f, 0.80f, 0.55f}, {0.35f, 0.30f, 0.25f}, {0.30f, 0.35f, 0.45f}, {0.26f, 0.30f, 0.40f},
        {0.90f, 0.90f, 0.86f}, {0.70f, 0.55f, 0.35f}, {0.20f, 0.35f, 0.70f}, FloorKind::Carpet, WallKind::Paint, 0.5}},
      {"2PO1-A", "two-person office", {-8.5, 1, -4, 6},
       {{0.60f, 0.78f, 0.60f}, {0.25f, 0.30f, 0.25f}, {0.25f, 0.32f, 0.28f}, {0.22f, 0.28f, 0.24f},
        {0.90f, 0.92f, 0.90f}, {0.55f, 0.55f, 0.58f}, {0.75f, 0.30f, 0.30f}, FloorKind::Carpet, WallKind::Paint, 0.5}},
      {"2PO2-A", "two-person office", {-4, 1, 0.5, 6},
       {{0.60f, 0.70f, 0.85f}, {0.30f, 0.30f, 0.40f}, {0.40f, 0.32f, 0.25f}, {0.35f, 0.28f, 0.22f},
        {0.92f, 0.92f, 0.95f}, {0.85f, 0.85f, 0.82f}, {0.85f, 0.60f, 0.15f}, FloorKind::Carpet, WallKind::Paint, 0.5}},
      {"CR-A", "corridor", {-12, -1, 12, 1},
       {{0.82f, 0.82f, 0.80f}, {0.30f, 0.30f, 0.30f}, {0.55f, 0.50f, 0.42f}, {0.45f, 0.40f, 0.33f},
        {0.88f, 0.88f, 0.88f}, {0.45f, 0.45f, 0.50f}, {0.70f, 0.20f, 0.15f}, FloorKind::Linoleum, WallKind::Paint,
        1.0}},
      {"KT-A", "kitchen", {-12, -5, -7, -1},
       {{0.90f, 0.65f, 0.45f}, {0.40f, 0.25f, 0.15f}, {0.85f, 0.85f, 0.85f}, {0.35f, 0.35f, 0.40f},
        {0.92f, 0.90f, 0.86f}, {0.55f, 0.25f, 0.18f}, {0.20f, 0.55f, 0.30f}, FloorKind::Tiles, WallKind::Paint, 0.3}},
      {"LO-A", "large office", {0.5, 1, 8.5, 6},
       {{0.72f, 0.62f, 0.80f}, {0.30f, 0.25f, 0.35f}, {0.60f, 0.42f, 0.25f}, {0.52f, 0.36f, 0.20f},
        {0.90f, 0.90f, 0.92f}, {0.30f, 0.30f, 0.33f}, {0.95f, 0.85f, 0.25f}, FloorKind::Parquet, WallKind::Paint,
        0.12}},
      {"PA-A", "printer area", {8.5, 1, 12, 6},
       {{0.55f, 0.80f, 0.78f}, {0.20f, 0.35f, 0.35f}, {0.45f, 0.45f, 0.48f}, {0.40f, 0.40f, 0.43f},
        {0.90f, 0.92f, 0.92f}, {0.80f, 0.75f, 0.60f}, {0.60f, 0.20f, 0.55f}, FloorKind::Linoleum, WallKind::Paint,
        0.6}},
      {"ST-A", "stairwell", {-7, -5, -3.5, -1},
       {{0.62f, 0.62f, 0.60f}, {0.25f, 0.25f, 0.25f}, {0.50f, 0.50f, 0.50f}, {0.44f, 0.44f, 0.44f},
        {0.75f, 0.75f, 0.74f}, {0.45f, 0.40f, 0.35f}, {0.95f, 0.80f, 0.10f}, FloorKind::Concrete, WallKind::Concrete,
        1.0}},
      {"TL-A", "toilet", {-3.5, -5, 0, -1},
       {{0.90f, 0.92f, 0.92f}, {0.50f, 0.55f, 0.60f}, {0.35f, 0.45f, 0.60f}, {0.80f, 0.82f, 0.85f},
        {0.95f, 0.95f, 0.95f}, {0.40f, 0.55f, 0.70f}, {0.15f, 0.30f, 0.60f}, FloorKind::Tiles, WallKind::Tiles, 0.2}},
  };
  for (const auto& s : specs) {
    RoomStyle st = s.style;
    st.wall = jitter(st.wall, rng);
    st.floor = jitter(st.floor, rng);
    st.furniture = jitter(st.furniture, rng);
    b.rooms.push_back({s.name, s.description, s.rect, st});
  }
  b.bounds = {-12, -5, 12, 6};

  PlanBuilder p(b);
  // Outline, counter-clockwise, with windows {from, to, z0, z1} in world coordinates along each wall.
  p.outer_wall({-12, -5}, {0, -5}, {{-11, -9.5, 0.9, 2.2}, {-9, -8, 0.9, 2.2}, {-6, -4.5, 0.5, 2.4},
                                    {-2.5, -1.2, 1.6, 2.2}});
  p.outer_wall({0, -5}, {0, -1}, {});
  p.outer_wall({0, -1}, {12, -1}, {{1, 3, 0.9, 2.2}, {5, 7, 0.9, 2.2}, {9, 11, 0.9, 2.2}});
  p.outer_wall({12, -1}, {12, 6}, {{-0.6, 0.6, 0.9, 2.2}, {2, 4, 0.9, 2.2}});
  p.outer_wall({12, 6}, {-12, 6}, {{9.5, 11, 0.9, 2.2}, {4.5, 6.5, 0.9, 2.2}, {1.5, 3.5, 0.9, 2.2},
                                   {-3.2, -1.2, 0.9, 2.2}, {-5.9, -4.7, 0.9, 2.2}, {-7.8, -6.6, 0.9, 2.2},
                                   {-11, -9.5, 0.9, 2.2}});
  p.outer_wall({-12, 6}, {-12, -5}, {{2.5, 4.5, 0.9, 2.2}, {-0.6, 0.6, 0.9, 2.2}, {-3.5, -2, 0.9, 2.2}});

  // Corridor walls with the doors (u measured from x = -12). PA-A is an alcove with a wide opening.
  p.wall({-12, 1}, {12, 1},
         {{-10.25 + 12, 0.9, door}, {-6.0 + 12, 0.9, door}, {-1.5 + 12, 0.9, door}, {3.0 + 12, 0.9, door},
          {10.25 + 12, 2.5, 2.3}});
  p.wall({-12, -1}, {0, -1}, {{-9.5 + 12, 0.9, door}, {-5.25 + 12, 1.4, door}, {-1.5 + 12, 0.9, door}});
  // Walls between rooms.
  for (double x : {-8.5, -4.0, 0.5, 8.5}) p.wall({x, 1}, {x, 6});
  for (double x : {-7.0, -3.5}) p.wall({x, -5}, {x, -1});
  (void)H;

  b.doors = {{-10.25, 1}, {-6.0, 1}, {-1.5, 1}, {-11.5, 0}, {-9.5, -1},
             {3.0, 1},    {10.25, 1}, {-5.25, -1}, {-1.5, -1}};

  // Furniture along the walls, leaving each room's middle free for the robot's loop.
  auto room_color = [&](int r) { return b.rooms[static_cast<size_t>(r)].style.furniture; };
  auto box = [&](int r, Rect rect, double h, FurnitureKind k) { b.boxes.push_back({rect, h, k, room_color(r)}); };
  auto box_c = [&](Rect rect, double h, FurnitureKind k, Rgb c) { b.boxes.push_back({rect, h, k, jitter(c, rng)}); };
  // 1PO-A
  box(0, {-11.6, 5.2, -9.6, 5.95}, 0.75, FurnitureKind::Desk);
  box_c({-11.95, 2.5, -11.5, 4.2}, 1.9, FurnitureKind::Cabinet, {0.60f, 0.62f, 0.65f});
  box(0, {-8.95, 3.0, -8.55, 5.0}, 2.0, FurnitureKind::Shelf);
  // 2PO1-A
  box(1, {-8.4, 3.0, -7.6, 5.0}, 0.75, FurnitureKind::Desk);
  box(1, {-4.9, 3.0, -4.1, 5.0}, 0.75, FurnitureKind::Desk);
  box_c({-7.0, 5.5, -5.5, 5.95}, 1.2, FurnitureKind::Cabinet, {0.75f, 0.70f, 0.55f});
  // 2PO2-A
  box(2, {-3.9, 5.2, -2.0, 5.95}, 0.75, FurnitureKind::Desk);
  box(2, {-0.3, 2.0, 0.4, 4.0}, 0.75, FurnitureKind::Desk);
  box_c({-3.95, 1.5, -3.55, 3.5}, 2.0, FurnitureKind::Shelf, {0.45f, 0.30f, 0.20f});
  box_c({-0.2, 5.3, 0.3, 5.8}, 1.3, FurnitureKind::Plant, {0.15f, 0.45f, 0.15f});
  // CR-A
  box_c({-7.5, 0.6, -6.5, 0.95}, 0.45, FurnitureKind::Bench, {0.50f, 0.30f, 0.20f});
  box_c({3.3, -0.95, 4.5, -0.6}, 1.2, FurnitureKind::Cabinet, {0.55f, 0.55f, 0.60f});
  box_c({-2.7, 0.8, -2.4, 0.98}, 0.7, FurnitureKind::Cabinet, {0.80f, 0.10f, 0.10f});
  // KT-A
  box(4, {-11.9, -4.95, -8.0, -4.35}, 0.9, FurnitureKind::Counter);
  box_c({-7.7, -4.95, -7.05, -4.2}, 1.8, FurnitureKind::Fridge, {0.90f, 0.90f, 0.92f});
  box(4, {-11.95, -4.3, -11.35, -2.5}, 0.9, FurnitureKind::Counter);
  box_c({-10.0, -3.3, -9.0, -2.7}, 0.75, FurnitureKind::Desk, {0.75f, 0.70f, 0.60f});
  // LO-A
  box(5, {1.0, 5.2, 4.0, 5.95}, 0.75, FurnitureKind::Desk);
  box(5, {5.0, 5.2, 8.0, 5.95}, 0.75, FurnitureKind::Desk);
  box(5, {7.7, 1.5, 8.4, 4.0}, 0.75, FurnitureKind::Desk);
  box_c({0.55, 2.0, 1.0, 4.5}, 1.9, FurnitureKind::Cabinet, {0.80f, 0.78f, 0.70f});
  box_c({3.8, 3.0, 5.2, 3.8}, 0.75, FurnitureKind::Desk, {0.65f, 0.50f, 0.30f});
  // PA-A
  box(6, {11.2, 3.0, 11.9, 3.8}, 1.1, FurnitureKind::Printer);
  box_c({9.0, 5.2, 10.2, 5.9}, 1.3, FurnitureKind::Printer, {0.85f, 0.85f, 0.85f});
  box(6, {11.5, 4.2, 11.95, 5.8}, 1.8, FurnitureKind::Shelf);
  box(6, {8.55, 2.5, 9.0, 4.0}, 1.0, FurnitureKind::Cabinet);
  // ST-A: a flight of eight steps up along the east wall, behind a railing.
  for (int k = 0; k < 8; ++k) {
    const double y1 = -2.0 - 0.36 * k;
    box(7, {-4.5, y1 - 0.36, -3.55, y1}, 0.17 * (k + 1), FurnitureKind::Stair);
  }
  box_c({-4.62, -4.9, -4.52, -2.0}, 1.0, FurnitureKind::Partition, b.rooms[7].style.accent);
  // TL-A: wash basins and two cubicle partitions.
  box_c({-3.45, -3.0, -2.95, -1.8}, 0.85, FurnitureKind::Sink, {0.92f, 0.92f, 0.95f});
  box(8, {-2.2, -5.0, -2.15, -3.8}, 2.0, FurnitureKind::Partition);
  box(8, {-1.1, -5.0, -1.05, -3.8}, 2.0, FurnitureKind::Partition);

  // Ceiling lamps.
  const std::vector<std::pair<int, Vec2>> lamps = {
      {0, {-10.25, 3.5}}, {1, {-6.25, 2.5}}, {1, {-6.25, 4.5}}, {2, {-1.75, 2.5}}, {2, {-1.75, 4.5}},
      {3, {-10, 0}},      {3, {-6, 0}},      {3, {-2, 0}},      {3, {2, 0}},      {3, {6, 0}},
      {3, {10, 0}},       {4, {-9.5, -3.0}}, {5, {2.5, 2.5}},   {5, {2.5, 4.5}},  {5, {6.5, 2.5}},
      {5, {6.5, 4.5}},    {6, {10.25, 3.5}}, {7, {-5.25, -3.0}}, {8, {-1.75, -2.5}}};
  for (const auto& [room, pos] : lamps) b.lamps.push_back({pos, room});
  return b;
}

}  // namespace omniloc::synth
