// Datasets: COLD file names, the prepared folder layout and CSV manifests.
#include "localization/dataset.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>

namespace omniloc {

namespace fs = std::filesystem;

// ---------------------------------------------------------------------------------------------------------
// File names
// ---------------------------------------------------------------------------------------------------------

namespace {

std::string_view basename_of(std::string_view path) {
  const size_t slash = path.find_last_of('/');
  return slash == std::string_view::npos ? path : path.substr(slash + 1);
}

// An extension is a final '.' followed by letters and digits with at least one letter, so that the decimal
// point of a name without extension ("..._a0.5") is not mistaken for one.
std::string_view strip_extension(std::string_view name) {
  const size_t dot = name.find_last_of('.');
  if (dot == std::string_view::npos || dot + 1 == name.size()) return name;
  bool letter = false;
  for (char c : name.substr(dot + 1)) {
    if (std::isalpha(static_cast<unsigned char>(c))) letter = true;
    else if (!std::isdigit(static_cast<unsigned char>(c))) return name;
  }
  return letter ? name.substr(0, dot) : name;
}

// Reads `prefix` then one finite number from `s`, advancing it. from_chars: locale-independent, and it takes
// negative and exponent forms; it rejects a leading '+', which COLD never writes.
bool read_field(std::string_view& s, std::string_view prefix, double* value) {
  if (s.substr(0, prefix.size()) != prefix) return false;
  s.remove_prefix(prefix.size());
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), *value);
  if (ec != std::errc() || end == s.data() || !std::isfinite(*value)) return false;
  s.remove_prefix(static_cast<size_t>(end - s.data()));
  return true;
}

}  // namespace

std::optional<Pose> try_parse_pose_filename(std::string_view path) {
  std::string_view s = strip_extension(basename_of(path));
  Pose pose;
  if (!read_field(s, "t", &pose.time) || !read_field(s, "_x", &pose.x) || !read_field(s, "_y", &pose.y) ||
      !read_field(s, "_a", &pose.heading))
    return std::nullopt;
  // What follows the heading is an augmentation tag (`__spot2`) or nothing.
  if (!s.empty() && s.front() != '_') return std::nullopt;
  return pose;
}

Pose parse_pose_filename(const std::string& path) {
  if (auto pose = try_parse_pose_filename(path)) return *pose;
  throw DatasetError("cannot read a pose from the file name '" + path +
                     "': expected t<time>_x<x>_y<y>_a<heading>[__tag].<ext>, e.g. t1.5_x-2.0_y3.25_a0.1.jpeg");
}

std::string pose_filename(const Pose& pose, const std::string& extension) {
  char buf[160];
  // Negative zero would print as "-0.000000"; normalise it so equal poses give equal names.
  auto clean = [](double v) { return v == 0.0 ? 0.0 : v; };
  std::snprintf(buf, sizeof buf, "t%.6f_x%.6f_y%.6f_a%.6f", clean(pose.time), clean(pose.x), clean(pose.y),
                clean(pose.heading));
  return std::string(buf) + extension;
}

bool is_image_file(std::string_view path) {
  const std::string_view name = basename_of(path);
  const size_t dot = name.find_last_of('.');
  if (dot == std::string_view::npos) return false;
  std::string ext(name.substr(dot + 1));
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext == "jpeg" || ext == "jpg" || ext == "png";
}

size_t Dataset::count_in_room(int room) const {
  return static_cast<size_t>(
      std::count_if(samples.begin(), samples.end(), [room](const Sample& s) { return s.room == room; }));
}

// ---------------------------------------------------------------------------------------------------------
// Labelling against a room list
// ---------------------------------------------------------------------------------------------------------

namespace {

std::vector<std::string> label_rooms(const std::set<std::string>& found, const DatasetOptions& options,
                                     const std::string& where) {
  if (!options.room_names) return {found.begin(), found.end()};
  std::vector<std::string> rooms = *options.room_names;
  if (!std::is_sorted(rooms.begin(), rooms.end()))
    throw std::invalid_argument("the reference room list must be sorted (labels are sorted folder order)");
  for (const auto& room : found) {
    if (!std::binary_search(rooms.begin(), rooms.end(), room)) {
      std::string known;
      for (const auto& r : rooms) known += (known.empty() ? "" : " ") + r;
      throw DatasetError(where + ": room '" + room + "' is not one of the training set's rooms (" + known + ")");
    }
  }
  return rooms;
}

int room_index(const std::vector<std::string>& rooms, const std::string& name) {
  return static_cast<int>(std::lower_bound(rooms.begin(), rooms.end(), name) - rooms.begin());
}

}  // namespace

// ---------------------------------------------------------------------------------------------------------
// Prepared folder layout
// ---------------------------------------------------------------------------------------------------------

Dataset load_folder_dataset(const std::string& split_dir, const DatasetOptions& options) {
  std::error_code ec;
  if (!fs::is_directory(split_dir, ec))
    throw DatasetError("dataset folder '" + split_dir + "' does not exist or is not a folder");
  std::map<std::string, std::vector<std::string>> files_by_room;  // sorted by room, files sorted below
  for (const auto& entry : fs::directory_iterator(split_dir)) {
    if (!entry.is_directory()) continue;  // stray files (a README, a manifest) next to the room folders
    const std::string room = entry.path().filename().string();
    auto& files = files_by_room[room];
    for (const auto& f : fs::directory_iterator(entry.path())) {
      if (f.is_directory())
        throw DatasetError("unexpected sub-folder '" + f.path().string() + "' inside room folder (expected images)");
      if (is_image_file(f.path().string())) files.push_back(f.path().string());
    }
    if (files.empty() && !options.allow_empty_rooms)
      throw DatasetError("room folder '" + entry.path().string() + "' holds no .jpeg/.jpg/.png images");
    std::sort(files.begin(), files.end());
  }
  if (files_by_room.empty()) throw DatasetError("dataset folder '" + split_dir + "' holds no room folders");

  std::set<std::string> found;
  for (const auto& [room, files] : files_by_room) found.insert(room);
  Dataset ds;
  ds.room_names = label_rooms(found, options, split_dir);
  for (const auto& [room, files] : files_by_room) {
    const int index = room_index(ds.room_names, room);
    for (const auto& path : files) {
      const Pose pose = parse_pose_filename(path);
      ds.samples.push_back({path, index, room, pose.x, pose.y, pose.heading, pose.time});
    }
  }
  return ds;
}

// ---------------------------------------------------------------------------------------------------------
// CSV manifest
// ---------------------------------------------------------------------------------------------------------

std::vector<std::string> split_csv_line(std::string_view line, const std::string& where) {
  std::vector<std::string> fields;
  std::string field;
  size_t i = 0;
  while (true) {
    field.clear();
    if (i < line.size() && line[i] == '"') {
      ++i;
      bool closed = false;
      while (i < line.size()) {
        if (line[i] == '"') {
          if (i + 1 < line.size() && line[i + 1] == '"') {
            field += '"';
            i += 2;
          } else {
            ++i;
            closed = true;
            break;
          }
        } else {
          field += line[i++];
        }
      }
      if (!closed) throw DatasetError(where + ": unterminated quoted field");
      if (i < line.size() && line[i] != ',')
        throw DatasetError(where + ": unexpected text after a closing quote");
    } else {
      while (i < line.size() && line[i] != ',') {
        if (line[i] == '"') throw DatasetError(where + ": quote inside an unquoted field");
        field += line[i++];
      }
    }
    fields.push_back(field);
    if (i >= line.size()) break;
    ++i;  // the comma
  }
  return fields;
}

namespace {

std::string trim(const std::string& s) {
  const size_t b = s.find_first_not_of(" \t");
  if (b == std::string::npos) return "";
  const size_t e = s.find_last_not_of(" \t");
  return s.substr(b, e - b + 1);
}

double parse_number(const std::string& text, const std::string& where, const std::string& column) {
  double v = 0;
  const std::string t = trim(text);
  const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
  if (t.empty() || ec != std::errc() || end != t.data() + t.size() || !std::isfinite(v))
    throw DatasetError(where + ": column '" + column + "' is not a number: '" + text + "'");
  return v;
}

}  // namespace

Dataset load_manifest(const std::string& csv_path, const DatasetOptions& options) {
  std::ifstream in(csv_path, std::ios::binary);
  if (!in) throw DatasetError("cannot open manifest '" + csv_path + "'");
  const fs::path base = fs::path(csv_path).parent_path();

  std::error_code ec;
  std::string line;
  int line_no = 0;
  std::map<std::string, int> column;
  struct Row {
    std::string path, room;
    double x, y, heading, time;
  };
  std::vector<Row> rows;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line_no == 1 && line.rfind("\xEF\xBB\xBF", 0) == 0) line.erase(0, 3);  // a spreadsheet's UTF-8 BOM
    if (trim(line).empty()) continue;
    const std::string where = csv_path + ":" + std::to_string(line_no);
    const auto fields = split_csv_line(line, where);
    if (column.empty()) {
      for (size_t i = 0; i < fields.size(); ++i) {
        const std::string name = trim(fields[i]);
        if (column.count(name)) throw DatasetError(where + ": column '" + name + "' appears twice in the header");
        column[name] = static_cast<int>(i);
      }
      for (const char* need : {"image", "room", "x", "y"})
        if (!column.count(need))
          throw DatasetError(where + ": the header lacks the column '" + need + "' (expected image,room,x,y)");
      continue;
    }
    if (fields.size() != column.size())
      throw DatasetError(where + ": " + std::to_string(fields.size()) + " fields, the header has " +
                         std::to_string(column.size()));
    Row row;
    row.path = trim(fields[column["image"]]);
    row.room = trim(fields[column["room"]]);
    if (row.path.empty()) throw DatasetError(where + ": empty image path");
    if (row.room.empty()) throw DatasetError(where + ": empty room name");
    row.x = parse_number(fields[column["x"]], where, "x");
    row.y = parse_number(fields[column["y"]], where, "y");
    row.heading = column.count("heading") ? parse_number(fields[column["heading"]], where, "heading") : 0.0;
    row.time = column.count("time") ? parse_number(fields[column["time"]], where, "time") : 0.0;
    const fs::path p(row.path);
    row.path = (p.is_absolute() ? p : base / p).lexically_normal().string();
    if (!fs::is_regular_file(row.path, ec)) throw DatasetError(where + ": image '" + row.path + "' does not exist");
    rows.push_back(std::move(row));
  }
  if (column.empty()) throw DatasetError("manifest '" + csv_path + "' is empty (expected a header image,room,x,y)");
  if (rows.empty()) throw DatasetError("manifest '" + csv_path + "' lists no images");

  std::set<std::string> found;
  for (const auto& r : rows) found.insert(r.room);
  Dataset ds;
  ds.room_names = label_rooms(found, options, csv_path);
  for (const auto& r : rows)
    ds.samples.push_back({r.path, room_index(ds.room_names, r.room), r.room, r.x, r.y, r.heading, r.time});
  std::stable_sort(ds.samples.begin(), ds.samples.end(),
                   [](const Sample& a, const Sample& b) { return a.room < b.room; });
  return ds;
}

Dataset load_dataset(const std::string& path, const DatasetOptions& options) {
  std::error_code ec;
  if (fs::is_regular_file(path, ec)) {
    if (path.size() >= 4 && path.compare(path.size() - 4, 4, ".csv") == 0) return load_manifest(path, options);
    throw DatasetError("'" + path + "' is a file but not a .csv manifest (expected a split folder or a .csv)");
  }
  return load_folder_dataset(path, options);
}

}  // namespace omniloc
