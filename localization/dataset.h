// Datasets of panoramas labelled with a room and a position.
//
// Two ways to describe one on disk:
//  * the authors' prepared layout (IndoorLocalizationSingleCNN): ROOT/<split>/<room>/<image>, with the splits
//    TrainingBaseline (training set and visual map), Validation, TestCloudy, TestNight, TestSunny and
//    TrainingDA/DA1..DA6. The room index is the room folder's position in sorted order; the pose comes from
//    the file name, COLD style: t<time>_x<x>_y<y>_a<heading>.<ext> (docs/datasets.md);
//  * a CSV manifest for bring-your-own data: header `image,room,x,y` (plus optional heading,time), image paths
//    relative to the CSV's folder.
//
//   Dataset train = load_dataset(root + "/TrainingBaseline");
//   Dataset test = load_dataset(root + "/TestSunny", {.room_names = &train.room_names});
#pragma once

#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace omniloc {

class DatasetError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The prepared layout's splits, and COLD-Freiburg part A's nine rooms (sorted, as the label indices are).
inline const std::vector<std::string> kPreparedSplits = {"TrainingBaseline", "Validation", "TestCloudy",
                                                         "TestNight", "TestSunny"};
inline const std::vector<std::string> kFreiburgRooms = {"1PO-A", "2PO1-A", "2PO2-A", "CR-A", "KT-A",
                                                        "LO-A",  "PA-A",   "ST-A",   "TL-A"};

// A pose as COLD writes it into file names: time in seconds, x and y in metres, heading in radians.
struct Pose {
  double time = 0, x = 0, y = 0, heading = 0;
};

// Parses the basename of `path`: t<time>_x<x>_y<y>_a<heading>[__<tag>].<ext>. Numbers may be negative or in
// exponent form (1.5e-03, -2E+1). Anything after the heading that starts with '_' (an augmentation tag such as
// `__spot2`) is ignored. Returns nullopt if the name does not follow the pattern.
std::optional<Pose> try_parse_pose_filename(std::string_view path);
// The same, throwing DatasetError naming the file.
Pose parse_pose_filename(const std::string& path);
// The COLD file name for a pose (6 decimals, as the database writes them), e.g.
// t1152904768.768371_x-8.640943_y2.861793_a-0.209387.jpeg for extension ".jpeg".
std::string pose_filename(const Pose& pose, const std::string& extension = ".jpeg");

// True for the image extensions a dataset may hold: .jpeg, .jpg, .png (any case).
bool is_image_file(std::string_view path);

struct Sample {
  std::string path;  // as found on disk (absolute or relative to the working folder)
  int room = -1;     // index into Dataset::room_names
  std::string room_name;
  double x = 0, y = 0, heading = 0, time = 0;
};

struct Dataset {
  std::vector<std::string> room_names;  // sorted; the label of room_names[i] is i
  std::vector<Sample> samples;          // ordered by room, then by file name

  size_t count_in_room(int room) const;
};

struct DatasetOptions {
  // The room list to label against (the training set's). A room not in it is an error naming it; rooms of
  // the list that the set does not hold are fine. Null: the set's own rooms, sorted.
  const std::vector<std::string>* room_names = nullptr;
  // An empty room folder is an error unless this is set.
  bool allow_empty_rooms = false;
};

// ROOT/<split>/<room>/<image> with `split_dir` = ROOT/<split>: one folder per room, images named by pose.
// Files that are not images are ignored; sub-folders inside a room folder are an error.
Dataset load_folder_dataset(const std::string& split_dir, const DatasetOptions& options = {});
// A CSV manifest (docs/datasets.md). Quoted fields ("a,b" and "" escapes) are understood; errors name the line.
Dataset load_manifest(const std::string& csv_path, const DatasetOptions& options = {});
// A .csv file -> load_manifest, a folder -> load_folder_dataset.
Dataset load_dataset(const std::string& path, const DatasetOptions& options = {});

// Splits one CSV line into fields (RFC 4180 quoting within the line). Throws DatasetError on an unterminated
// quote or text after a closing quote; `where` prefixes the message (e.g. "manifest.csv:12").
std::vector<std::string> split_csv_line(std::string_view line, const std::string& where);

}  // namespace omniloc
