// Raw COLD sequences, as the database ships them (and as `omniloc synth` writes them):
//
//   <seq>/omni_cam/t<time>_x<x>_y<y>_a<heading>.jpeg     omnidirectional images
//   <seq>/localization/places.lst                          "<image file name> <room label>" per line
//   <seq>/camera.json                                      (synthetic sequences only) the mirror's circle
//
// The folder name carries the lighting condition: seq1_cloudy1, seq2_night2, seq1_sunny1.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "localization/dataset.h"

namespace omniloc {

struct PlacesEntry {
  std::string file;  // as written in places.lst (a file name, or a path ending in one)
  std::string room;
};

// Splits each non-empty line at its LAST space (file names may contain spaces, room labels do not). Errors
// (DatasetError) name the file and line.
std::vector<PlacesEntry> parse_places_lst(const std::string& text, const std::string& name_for_errors);
std::vector<PlacesEntry> read_places_lst(const std::string& path);

enum class Condition { Cloudy, Night, Sunny };
const char* condition_name(Condition c);  // "cloudy", "night", "sunny"
// The prepared-layout split a test sequence of this condition goes to: TestCloudy, TestNight, TestSunny.
const char* test_split_name(Condition c);
// The condition word in a sequence folder's name (case-insensitive; seq1_cloudy1 -> Cloudy). Throws
// DatasetError naming the folder when the name holds none or more than one of them.
Condition condition_from_sequence_name(const std::string& sequence_dir);

struct ColdFrame {
  std::string image_path;  // <seq>/omni_cam/<file>
  std::string room;
  Pose pose;
};

struct ColdSequence {
  std::string dir;
  std::vector<ColdFrame> frames;  // in capture order (by time, then name)
};

// Reads places.lst and pairs it with the images in omni_cam/. A listed image that is missing, a name that
// does not parse as a pose, or a sequence without images is an error naming the path. Images present but not
// listed are left out (COLD has a few frames outside any labelled place).
ColdSequence load_cold_sequence(const std::string& sequence_dir);

// The mirror circle stored in <seq>/camera.json by the synthetic renderer, if the file exists. The fields
// mean what imaging/unwrap.h's UnwrapParams fields mean (pixel centres at integer coordinates, x right, y
// down; first_column_deg aims panorama column 0's centre).
struct OmniCameraGeometry {
  double center_x = 0, center_y = 0;
  double inner_radius = 0, outer_radius = 0;
  int image_width = 0, image_height = 0;
  double first_column_deg = 0;
  bool clockwise = true;
  bool outer_radius_at_top = true;
};
std::optional<OmniCameraGeometry> read_camera_json(const std::string& sequence_dir);
void write_camera_json(const std::string& sequence_dir, const OmniCameraGeometry& geometry);

}  // namespace omniloc
