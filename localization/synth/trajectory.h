// Robot trajectories through the synthetic building: a tour along the corridor from its west end to its east
// end that turns into every room on the way (through the door, a loop round the room's free middle, back out),
// sampled every `step` metres with the heading along the path.
#pragma once

#include <cstdint>
#include <vector>

#include "localization/synth/building.h"

namespace omniloc::synth {

struct TrajectoryOptions {
  double step = 0.07;              // metres between consecutive poses
  bool room_loops = true;          // false: only a short visit inside each room (the --small building)
  double lateral_amplitude = 0.0;  // metres: a smooth sideways wander, so repeated runs differ slightly
  uint64_t seed = 1;               // phases of the wander and the timing jitter
  double speed = 0.35;             // metres per second, for the time stamps
  double start_time = 1152904000.0;
};

struct TrajectoryPose {
  double x = 0, y = 0, heading = 0, time = 0;
  int room = -1;
};

// The corner points of the tour (before sampling and wander).
std::vector<Vec2> tour_waypoints(const Building& building, bool room_loops);
std::vector<TrajectoryPose> make_trajectory(const Building& building, const TrajectoryOptions& options);

// The smallest distance from any pose to any furniture footprint or wall (a sanity figure for the plan).
double min_clearance(const Building& building, const std::vector<TrajectoryPose>& poses);

}  // namespace omniloc::synth
