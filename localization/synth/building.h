// The synthetic building: a 2D floor plan like COLD-Freiburg part A, extruded to 3D.
//
// Nine axis-aligned rooms tile the plan (a room's label is the rectangle a position falls in). Walls are
// zero-thickness vertical segments, solid over a height range: a full wall is solid from the floor to the
// ceiling, a doorway leaves a lintel segment solid only above the door. Windows are regions of outer walls
// (they show the sky or the night, the renderer does not see outside). Furniture is axis-aligned boxes standing
// on the floor. Ceiling lamps belong to rooms. Coordinates are metres in a building frame (x east, y north),
// with the origin in the corridor as COLD's frames have it, so positions are negative and positive.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace omniloc::synth {

struct Vec2 {
  double x = 0, y = 0;
};
struct Vec3 {
  double x = 0, y = 0, z = 0;
};
struct Rgb {
  float r = 0, g = 0, b = 0;
};

struct Rect {
  double x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  bool contains(double x, double y) const { return x >= x0 && x < x1 && y >= y0 && y < y1; }
};

enum class FloorKind { Carpet, Tiles, Linoleum, Concrete, Parquet };
enum class WallKind { Paint, Tiles, Concrete };

// Colours are linear albedos in [0, 1].
struct RoomStyle {
  Rgb wall, trim, floor, floor_alt, ceiling, furniture, accent;
  FloorKind floor_kind = FloorKind::Carpet;
  WallKind wall_kind = WallKind::Paint;
  double floor_tile_m = 0.4;
};

struct Room {
  std::string name;  // COLD label, e.g. "2PO1-A"
  std::string description;
  Rect rect;
  RoomStyle style;
};

struct Window {
  double u0 = 0, u1 = 0;  // along the wall segment, metres from its start
  double z0 = 0.9, z1 = 2.2;
};

struct Wall {
  Vec2 a, b;                 // the segment
  double z0 = 0, z1 = 2.6;   // solid height range (a door lintel: z0 = door height)
  bool outer = false;        // on the building's outline (windows look outside)
  std::vector<Window> windows;
};

enum class FurnitureKind { Desk, Cabinet, Shelf, Counter, Fridge, Printer, Stair, Partition, Sink, Plant, Bench };

struct Box {
  Rect rect;
  double height = 0.75;
  FurnitureKind kind = FurnitureKind::Desk;
  Rgb color;
};

struct Lamp {
  Vec2 position;  // on the ceiling
  int room = 0;
};

struct Building {
  std::vector<Room> rooms;  // in the sorted order of their names (= label order)
  std::vector<Wall> walls;
  std::vector<Box> boxes;
  std::vector<Lamp> lamps;
  double ceiling_height = 2.6;
  double door_height = 2.05;
  Rect bounds;  // the outline's bounding box

  // The room whose rectangle holds (x, y), or -1 outside the building.
  int room_at(double x, double y) const;
  // Centre of the doorway from room `room` to the corridor (or the open side of an alcove).
  Vec2 door_of(int room) const { return doors.at(static_cast<size_t>(room)); }
  std::vector<Vec2> doors;  // per room; the corridor's entry is its west end
};

// The building, COLD-Freiburg part A's nine rooms: 1PO-A one-person office, 2PO1-A and 2PO2-A two-person
// offices, CR-A the corridor, KT-A kitchen, LO-A large office, PA-A printer area, ST-A stairwell, TL-A toilet.
// The seed varies colours and furniture details, not the plan.
Building make_freiburg_like_building(uint64_t seed);

}  // namespace omniloc::synth
