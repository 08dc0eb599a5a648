// Raw COLD sequences: places.lst, the condition in the folder name, camera.json.
#include "localization/cold_sequence.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

namespace omniloc {

namespace fs = std::filesystem;

std::vector<PlacesEntry> parse_places_lst(const std::string& text, const std::string& name_for_errors) {
  std::vector<PlacesEntry> entries;
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    while (!line.empty() && (line.back() == '\r' || line.back() == ' ' || line.back() == '\t')) line.pop_back();
    const size_t first = line.find_first_not_of(" \t");
    if (first == std::string::npos) continue;
    line.erase(0, first);
    const size_t cut = line.find_last_of(" \t");
    const std::string where = name_for_errors + ":" + std::to_string(line_no);
    if (cut == std::string::npos) throw DatasetError(where + ": expected '<image file> <room>', got '" + line + "'");
    std::string file = line.substr(0, cut);
    while (!file.empty() && (file.back() == ' ' || file.back() == '\t')) file.pop_back();
    entries.push_back({file, line.substr(cut + 1)});
  }
  return entries;
}

std::vector<PlacesEntry> read_places_lst(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DatasetError("cannot open '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  auto entries = parse_places_lst(ss.str(), path);
  if (entries.empty()) throw DatasetError("'" + path + "' lists no images");
  return entries;
}

const char* condition_name(Condition c) {
  switch (c) {
    case Condition::Cloudy: return "cloudy";
    case Condition::Night: return "night";
    case Condition::Sunny: return "sunny";
  }
  return "?";
}

const char* test_split_name(Condition c) {
  switch (c) {
    case Condition::Cloudy: return "TestCloudy";
    case Condition::Night: return "TestNight";
    case Condition::Sunny: return "TestSunny";
  }
  return "?";
}

Condition condition_from_sequence_name(const std::string& sequence_dir) {
  std::string name = fs::path(sequence_dir).lexically_normal().filename().string();
  if (name.empty()) name = fs::path(sequence_dir).lexically_normal().parent_path().filename().string();
  std::string lower = name;
  for (char& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  std::vector<Condition> found;
  for (Condition c : {Condition::Cloudy, Condition::Night, Condition::Sunny})
    if (lower.find(condition_name(c)) != std::string::npos) found.push_back(c);
  if (found.size() != 1)
    throw DatasetError("sequence folder '" + sequence_dir + "': its name must contain exactly one of the conditions " +
                       "cloudy, night, sunny (like seq1_cloudy1), so the test split is known");
  return found.front();
}

ColdSequence load_cold_sequence(const std::string& sequence_dir) {
  const fs::path dir(sequence_dir);
  const fs::path images = dir / "omni_cam";
  const fs::path places = dir / "localization" / "places.lst";
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw DatasetError("sequence folder '" + sequence_dir + "' does not exist");
  if (!fs::is_directory(images, ec))
    throw DatasetError("sequence '" + sequence_dir + "' has no omni_cam/ folder (expected <seq>/omni_cam/*.jpeg)");
  if (!fs::is_regular_file(places, ec))
    throw DatasetError("sequence '" + sequence_dir + "' has no localization/places.lst");

  ColdSequence seq;
  seq.dir = sequence_dir;
  for (const auto& e : read_places_lst(places.string())) {
    const std::string file = fs::path(e.file).filename().string();
    const fs::path image = images / file;
    if (!fs::is_regular_file(image, ec))
      throw DatasetError(places.string() + " lists '" + e.file + "' but " + image.string() + " does not exist");
    Pose pose;
    try {
      pose = parse_pose_filename(file);
    } catch (const DatasetError& err) {
      throw DatasetError(places.string() + ": " + err.what());
    }
    seq.frames.push_back({image.string(), e.room, pose});
  }
  std::stable_sort(seq.frames.begin(), seq.frames.end(), [](const ColdFrame& a, const ColdFrame& b) {
    return a.pose.time != b.pose.time ? a.pose.time < b.pose.time : a.image_path < b.image_path;
  });
  for (size_t i = 1; i < seq.frames.size(); ++i)
    if (seq.frames[i].image_path == seq.frames[i - 1].image_path)
      throw DatasetError(places.string() + " lists '" + seq.frames[i].image_path + "' twice");
  return seq;
}

std::optional<OmniCameraGeometry> read_camera_json(const std::string& sequence_dir) {
  const fs::path path = fs::path(sequence_dir) / "camera.json";
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return std::nullopt;
  std::ifstream in(path);
  nlohmann::json j;
  try {
    in >> j;
    OmniCameraGeometry g;
    g.center_x = j.at("center_x").get<double>();
    g.center_y = j.at("center_y").get<double>();
    g.inner_radius = j.at("inner_radius").get<double>();
    g.outer_radius = j.at("outer_radius").get<double>();
    g.image_width = j.value("image_width", 0);
    g.image_height = j.value("image_height", 0);
    g.first_column_deg = j.value("first_column_deg", 0.0);
    g.clockwise = j.value("clockwise", true);
    g.outer_radius_at_top = j.value("outer_radius_at_top", true);
    if (!(g.inner_radius >= 0 && g.outer_radius > g.inner_radius))
      throw DatasetError(path.string() + ": radii must satisfy 0 <= inner_radius < outer_radius");
    return g;
  } catch (const nlohmann::json::exception& e) {
    throw DatasetError(path.string() + ": " + e.what());
  }
}

void write_camera_json(const std::string& sequence_dir, const OmniCameraGeometry& g) {
  nlohmann::json j = {{"center_x", g.center_x},
                      {"center_y", g.center_y},
                      {"inner_radius", g.inner_radius},
                      {"outer_radius", g.outer_radius},
                      {"image_width", g.image_width},
                      {"image_height", g.image_height},
                      {"first_column_deg", g.first_column_deg},
                      {"clockwise", g.clockwise},
                      {"outer_radius_at_top", g.outer_radius_at_top}};
  const fs::path path = fs::path(sequence_dir) / "camera.json";
  std::ofstream out(path);
  if (!out) throw DatasetError("cannot write '" + path.string() + "'");
  out << j.dump(2) << "\n";
}

}  // namespace omniloc
