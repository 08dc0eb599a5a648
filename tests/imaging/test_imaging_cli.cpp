// `omniloc augment` and `omniloc unwrap` end to end on small generated data.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <numbers>

#include "common/test_util.h"
#include "engine/random.h"
#include "imaging/augment.h"
#include "imaging/unwrap.h"
#include "localization/dataset.h"

namespace omniloc {
namespace {

namespace fs = std::filesystem;

Image random_image(int w, int h, uint64_t seed) {
  Rng rng(seed);
  Image im = Image::blank(w, h);
  for (uint8_t& p : im.pixels) p = static_cast<uint8_t>(rng.uniform_int(256));
  return im;
}

// 10 images in 3 rooms (4 + 3 + 3), COLD names, PNG and JPEG mixed.
std::map<std::string, Pose> make_baseline(const std::string& dir) {
  const char* rooms[] = {"CR-A", "KT-A", "PA-A"};
  std::map<std::string, Pose> poses;  // by file name
  for (int i = 0; i < 10; ++i) {
    const std::string room = rooms[i < 4 ? 0 : i < 7 ? 1 : 2];
    fs::create_directories(dir + "/" + room);
    const Pose pose{.time = 1152904768.5 + i, .x = -8.640943 + i * 0.37, .y = 2.861793 - i * 0.21,
                    .heading = -3.0 + 0.6 * i};
    const std::string name = pose_filename(pose, i % 2 ? ".png" : ".jpeg");
    write_image(dir + "/" + room + "/" + name, random_image(64, 16, i));
    poses[name] = parse_pose_filename(name);
  }
  return poses;
}

size_t count_files(const fs::path& dir) {
  size_t n = 0;
  for (const auto& f : fs::recursive_directory_iterator(dir)) n += f.is_regular_file();
  return n;
}

TEST(AugmentCli, WritesTheSixDatasetsWithExactCounts) {
  const std::string dir = test::temp_dir();
  const auto poses = make_baseline(dir + "/TrainingBaseline");
  std::string out;
  ASSERT_EQ(test::run_omniloc({"augment", "--in", dir + "/TrainingBaseline", "--out", dir + "/TrainingDA", "--seed",
                               "5", "--threads", "2"}, &out), 0) << out;
  const size_t expected[] = {0, 60, 60, 70, 60, 60, 360};
  for (int k = 1; k <= 6; ++k) {
    const fs::path da = fs::path(dir) / "TrainingDA" / ("DA" + std::to_string(k));
    EXPECT_EQ(count_files(da), expected[k]) << da;
    EXPECT_EQ(count_files(da / "CR-A"), expected[k] / 10 * 4) << da;
    EXPECT_EQ(count_files(da / "KT-A"), expected[k] / 10 * 3) << da;
  }
  // Every name still parses to the original's position; rotated copies carry the turned heading.
  size_t rotated = 0;
  for (const auto& f : fs::recursive_directory_iterator(fs::path(dir) / "TrainingDA")) {
    if (!f.is_regular_file()) continue;
    const std::string name = f.path().filename().string();
    const Pose p = parse_pose_filename(name);
    const std::string original =
        name.find("__") == std::string::npos ? name : name.substr(0, name.find("__")) + f.path().extension().string();
    const size_t tag = name.find("__rot");
    if (tag == std::string::npos) {
      ASSERT_TRUE(poses.count(original)) << name;
      EXPECT_EQ(p.x, poses.at(original).x) << name;
      EXPECT_EQ(p.y, poses.at(original).y) << name;
      EXPECT_EQ(p.heading, poses.at(original).heading) << name;
      continue;
    }
    ++rotated;
    const int deg = std::stoi(name.substr(tag + 5, 3));
    bool matched = false;
    for (const auto& [orig_name, orig] : poses) {
      if (orig.x != p.x || orig.y != p.y || orig.time != p.time) continue;
      matched = true;
      const double want = std::remainder(orig.heading + deg * std::numbers::pi / 180, 2 * std::numbers::pi);
      EXPECT_NEAR(std::remainder(p.heading - want, 2 * std::numbers::pi), 0.0, 1e-6) << name;  // 6 decimals
      EXPECT_GT(p.heading, -std::numbers::pi - 1e-6);
      EXPECT_LE(p.heading, std::numbers::pi + 1e-6);
      EXPECT_EQ(f.path().extension(), fs::path(orig_name).extension());
    }
    EXPECT_TRUE(matched) << name;
  }
  EXPECT_EQ(rotated, 350u);
  // A rotated PNG copy is exactly the shifted original (PNG is lossless).
  const fs::path rot_png = fs::path(dir) / "TrainingDA/DA6/CR-A" /
                           (pose_filename({.time = 1152904769.5, .x = -8.640943 + 0.37, .y = 2.861793 - 0.21,
                                           .heading = std::remainder(-2.4 + std::numbers::pi / 2, 2 * std::numbers::pi)},
                                          "")  + "__rot090.png");
  ASSERT_TRUE(fs::exists(rot_png)) << rot_png;
  EXPECT_EQ(read_image(rot_png.string()).pixels, augment::rotate_panorama(random_image(64, 16, 1), 9).pixels);
}

TEST(AugmentCli, DeterministicAcrossThreadCountsAndSelectable) {
  const std::string dir = test::temp_dir();
  make_baseline(dir + "/base");
  std::string out;
  ASSERT_EQ(test::run_omniloc({"augment", "--in", dir + "/base", "--out", dir + "/a", "--only", "DA1,DA6",
                               "--rotations", "30", "--threads", "1"}, &out), 0) << out;
  ASSERT_EQ(test::run_omniloc({"augment", "--in", dir + "/base", "--out", dir + "/b", "--only", "da1,6",
                               "--rotations", "30", "--threads", "2"}, &out), 0) << out;
  EXPECT_EQ(count_files(fs::path(dir) / "a/DA1"), 60u);
  EXPECT_EQ(count_files(fs::path(dir) / "a/DA6"), 310u);  // 10 x 31
  EXPECT_FALSE(fs::exists(fs::path(dir) / "a/DA4"));
  for (const auto& f : fs::recursive_directory_iterator(fs::path(dir) / "a")) {
    if (!f.is_regular_file()) continue;
    const fs::path other = fs::path(dir) / "b" / fs::relative(f.path(), fs::path(dir) / "a");
    ASSERT_TRUE(fs::exists(other)) << other;
    EXPECT_EQ(test::read_file_bytes(f.path().string()), test::read_file_bytes(other.string())) << other;
  }
  EXPECT_EQ(test::run_omniloc({"augment", "--in", dir + "/base", "--out", dir + "/c", "--only", "DA7"}, &out), 2);
  EXPECT_EQ(test::run_omniloc({"augment", "--in", dir + "/nothing", "--out", dir + "/c"}, &out), 1);
  EXPECT_NE(out.find("nothing"), std::string::npos) << out;
}

TEST(AugmentCli, PreviewSheetListsEveryEffect) {
  const std::string dir = test::temp_dir();
  write_image(dir + "/pano.png", random_image(128, 32, 9));
  std::string out;
  ASSERT_EQ(test::run_omniloc({"augment", "--preview", dir + "/pano.png", "--out", dir + "/sheet.png"}, &out), 0) << out;
  const Image sheet = read_image(dir + "/sheet.png");
  // 7 columns (DA3's six copies, seven rotations shown) of 64 px cells plus 4 px gaps; 7 rows.
  EXPECT_EQ(sheet.width, 4 + 7 * (64 + 4));
  EXPECT_EQ(sheet.height, 4 + 7 * (16 + 14 + 4));
  for (const char* label : {"original", "DA1 spot160", "DA2 shadow100", "DA3 bright020", "DA3 dark050",
                            "DA4 contrast175", "DA5 sat025", "DA6 rot010", "DA6 rot350"})
    EXPECT_NE(out.find(label), std::string::npos) << label << "\n" << out;
}

TEST(UnwrapCli, FileAndFolderModesMatchTheLibrary) {
  const std::string dir = test::temp_dir();
  // A bright ring with angular stripes on a dark background, and a dark camera blob in the middle.
  Image omni = Image::blank(200, 180, 3, 5);
  const double cx = 101.4, cy = 88.6;
  for (int y = 0; y < omni.height; ++y)
    for (int x = 0; x < omni.width; ++x) {
      const double r = std::hypot(x - cx, y - cy), t = std::atan2(-(y - cy), x - cx);
      if (r < 20 || r > 80) continue;
      uint8_t* p = omni.at(x, y);
      p[0] = static_cast<uint8_t>(150 + 90 * std::sin(6 * t));
      p[1] = static_cast<uint8_t>(100 + r);
      p[2] = 120;
    }
  write_image(dir + "/omni.png", omni);
  UnwrapParams p{.center_x = cx, .center_y = cy, .inner_radius = 20, .outer_radius = 80, .width = 128,
                 .height = 32, .first_column_deg = 90};
  std::string out;
  ASSERT_EQ(test::run_omniloc({"unwrap", "--in", dir + "/omni.png", "--out", dir + "/pano.png", "--center",
                               "101.4,88.6", "--radii", "20,80", "--width", "128", "--height", "32",
                               "--first-column-deg", "90"}, &out), 0) << out;
  EXPECT_EQ(read_image(dir + "/pano.png").pixels, unwrap(omni, p).pixels);
  // Estimated circle: within a pixel of the truth, so the output is close to the exact unwrap.
  ASSERT_EQ(test::run_omniloc({"unwrap", "--in", dir + "/omni.png", "--out", dir + "/auto.png"}, &out), 0) << out;
  EXPECT_NE(out.find("estimated mirror circle"), std::string::npos) << out;
  EXPECT_EQ(read_image(dir + "/auto.png").width, 512);
  // Folder mode.
  fs::create_directories(dir + "/in");
  write_image(dir + "/in/a.png", omni);
  write_image(dir + "/in/b.png", omni);
  ASSERT_EQ(test::run_omniloc({"unwrap", "--in", dir + "/in", "--out", dir + "/out", "--center", "101.4,88.6",
                               "--radii", "20,80", "--width", "128", "--height", "32", "--first-column-deg", "90"},
                              &out), 0) << out;
  EXPECT_EQ(read_image(dir + "/out/b.png").pixels, unwrap(omni, p).pixels);
  EXPECT_EQ(test::run_omniloc({"unwrap", "--in", dir + "/omni.png", "--out", dir + "/x.png", "--center", "1;2",
                               "--radii", "20,80"}, &out), 2);
  EXPECT_EQ(test::run_omniloc({"unwrap", "--in", dir + "/omni.png", "--out", dir + "/x.png", "--center", "1,2",
                               "--radii", "80,20"}, &out), 2);
}

}  // namespace
}  // namespace omniloc
