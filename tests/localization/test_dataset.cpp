// Datasets: COLD file names, the prepared layout, CSV manifests, places.lst.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "common/test_util.h"
#include "imaging/image.h"
#include "localization/cold_sequence.h"
#include "localization/dataset.h"

namespace omniloc {
namespace {

namespace fs = std::filesystem;

// Parsed numbers must equal what strtod-style decimal reading gives exactly (from_chars is correctly
// rounded), so the comparisons are exact.
TEST(PoseFilename, ParsesTheColdForm) {
  const Pose p = parse_pose_filename("/data/seq2/omni_cam/t1152904768.768371_x-8.640943_y2.861793_a-0.209387.jpeg");
  EXPECT_EQ(p.time, 1152904768.768371);
  EXPECT_EQ(p.x, -8.640943);
  EXPECT_EQ(p.y, 2.861793);
  EXPECT_EQ(p.heading, -0.209387);
}

TEST(PoseFilename, ExponentsNegativesAndAugmentationSuffix) {
  const Pose a = parse_pose_filename("t1.5e+09_x1.5e-03_y-2E+1_a3.png");
  EXPECT_EQ(a.time, 1.5e9);
  EXPECT_EQ(a.x, 1.5e-3);
  EXPECT_EQ(a.y, -20.0);
  EXPECT_EQ(a.heading, 3.0);
  const Pose b = parse_pose_filename("dir.with.dots/t1.0_x-1.5_y2.0_a0.1__spot2.jpeg");
  EXPECT_EQ(b.x, -1.5);
  EXPECT_EQ(b.y, 2.0);
  EXPECT_EQ(b.heading, 0.1);
  const Pose c = parse_pose_filename("t1_x2_y3_a-4.5__rot10__contrast3.JPG");
  EXPECT_EQ(c.heading, -4.5);
  // No extension at all: the decimal point of the heading is not an extension.
  EXPECT_EQ(parse_pose_filename("t1_x2_y3_a0.25").heading, 0.25);
}

TEST(PoseFilename, RejectsMalformedNames) {
  for (const char* bad : {"image.jpeg", "t1_x2_y3.jpeg", "t1_x2_a3_y4.jpeg", "tq_x1_y2_a3.jpeg", "t1_x_y2_a3.jpeg",
                          "t1_x2_y3_a4junk.jpeg", "t1_xnan_y2_a3.jpeg", "t1_xinf_y2_a3.jpeg", "t1_x+2_y3_a4.jpeg",
                          "", "x1_t2_y3_a4.jpeg"}) {
    EXPECT_FALSE(try_parse_pose_filename(bad).has_value()) << bad;
  }
  try {
    parse_pose_filename("/some/dir/holiday.jpeg");
    FAIL() << "expected DatasetError";
  } catch (const DatasetError& e) {
    EXPECT_NE(std::string(e.what()).find("/some/dir/holiday.jpeg"), std::string::npos) << e.what();
  }
}

TEST(PoseFilename, RoundTripsThroughPoseFilename) {
  const Pose p{1152904768.768371, -8.640943, 2.861793, -0.209387};
  const std::string name = pose_filename(p);
  EXPECT_EQ(name, "t1152904768.768371_x-8.640943_y2.861793_a-0.209387.jpeg");
  const Pose q = parse_pose_filename(name);
  EXPECT_EQ(q.x, p.x);
  EXPECT_EQ(q.heading, p.heading);
  EXPECT_EQ(pose_filename({0, -0.0, 0, -0.0}), "t0.000000_x0.000000_y0.000000_a0.000000.jpeg");
}

void touch_image(const fs::path& path) {
  fs::create_directories(path.parent_path());
  write_png(path.string(), Image::blank(4, 2, 3, 100));
}

TEST(FolderDataset, RoomOrderIsSortedAndCountsMatch) {
  const fs::path root = test::temp_dir();
  // Created out of order on purpose: labels must follow sorted names, not creation order.
  touch_image(root / "TrainingBaseline" / "TL-A" / "t3_x1_y1_a0.png");
  touch_image(root / "TrainingBaseline" / "1PO-A" / "t2_x-1_y5_a0.png");
  touch_image(root / "TrainingBaseline" / "1PO-A" / "t1_x-2_y5_a0.png");
  touch_image(root / "TrainingBaseline" / "CR-A" / "t4_x0_y0_a1.png");
  std::ofstream(root / "TrainingBaseline" / "CR-A" / "notes.txt") << "not an image";
  std::ofstream(root / "TrainingBaseline" / "README") << "stray file next to the rooms";
  const Dataset ds = load_dataset((root / "TrainingBaseline").string());
  EXPECT_EQ(ds.room_names, (std::vector<std::string>{"1PO-A", "CR-A", "TL-A"}));
  ASSERT_EQ(ds.samples.size(), 4u);
  EXPECT_EQ(ds.count_in_room(0), 2u);
  EXPECT_EQ(ds.count_in_room(1), 1u);
  EXPECT_EQ(ds.count_in_room(2), 1u);
  EXPECT_EQ(ds.samples[0].room_name, "1PO-A");
  EXPECT_EQ(ds.samples[0].x, -2.0);  // sorted by file name within a room
  EXPECT_EQ(ds.samples[3].room, 2);
  EXPECT_EQ(ds.samples[3].time, 3.0);
}

TEST(FolderDataset, TestSetIsLabelledAgainstTrainingRooms) {
  const fs::path root = test::temp_dir();
  for (const auto& room : kFreiburgRooms) touch_image(root / "TrainingBaseline" / room / "t1_x0_y0_a0.png");
  touch_image(root / "TestNight" / "KT-A" / "t5_x1_y2_a0.png");
  touch_image(root / "TestNight" / "ST-A" / "t6_x1_y3_a0.png");
  const Dataset train = load_dataset((root / "TrainingBaseline").string());
  EXPECT_EQ(train.room_names, kFreiburgRooms);
  const Dataset test = load_dataset((root / "TestNight").string(), {.room_names = &train.room_names});
  EXPECT_EQ(test.room_names, kFreiburgRooms);
  ASSERT_EQ(test.samples.size(), 2u);
  EXPECT_EQ(test.samples[0].room, 4);  // KT-A's index among all nine, not among the two present
  EXPECT_EQ(test.samples[1].room, 7);

  touch_image(root / "TestSunny" / "XX-B" / "t5_x1_y2_a0.png");
  try {
    load_dataset((root / "TestSunny").string(), {.room_names = &train.room_names});
    FAIL() << "expected DatasetError";
  } catch (const DatasetError& e) {
    EXPECT_NE(std::string(e.what()).find("'XX-B'"), std::string::npos) << e.what();
  }
}

TEST(FolderDataset, ErrorsNameThePath) {
  const fs::path root = test::temp_dir();
  auto expect_error = [](const std::string& path, const std::string& needle) {
    try {
      load_dataset(path);
      ADD_FAILURE() << "expected DatasetError for " << path;
    } catch (const DatasetError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expect_error((root / "Missing").string(), (root / "Missing").string());
  fs::create_directories(root / "Empty" / "CR-A");
  expect_error((root / "Empty").string(), (root / "Empty" / "CR-A").string());
  EXPECT_EQ(load_folder_dataset((root / "Empty").string(), {.allow_empty_rooms = true}).samples.size(), 0u);
  touch_image(root / "BadName" / "CR-A" / "IMG_0001.png");
  expect_error((root / "BadName").string(), "IMG_0001.png");
  fs::create_directories(root / "NoRooms");
  expect_error((root / "NoRooms").string(), "no room folders");
}

TEST(Manifest, ReadsQuotedFieldsAndRelativePaths) {
  const fs::path root = test::temp_dir();
  touch_image(root / "imgs" / "a, b.png");
  touch_image(root / "imgs" / "c.png");
  touch_image(root / "imgs" / "say \"hi\".png");
  std::ofstream(root / "data.csv") << "\xEF\xBB\xBFimage,room,x,y,heading\r\n"
                                   << "\"imgs/a, b.png\",kitchen,1.5,-2,0.5\r\n"
                                   << "\n"
                                   << "imgs/c.png, office ,-1e-1,3E+0,0\n"
                                   << "\"imgs/say \"\"hi\"\".png\",\"kitchen\",0,0,0\n";
  const Dataset ds = load_dataset((root / "data.csv").string());
  EXPECT_EQ(ds.room_names, (std::vector<std::string>{"kitchen", "office"}));
  ASSERT_EQ(ds.samples.size(), 3u);
  EXPECT_EQ(ds.samples[0].path, (root / "imgs" / "a, b.png").string());
  EXPECT_EQ(ds.samples[0].room, 0);
  EXPECT_EQ(ds.samples[0].x, 1.5);
  EXPECT_EQ(ds.samples[0].heading, 0.5);
  EXPECT_EQ(ds.samples[1].path, (root / "imgs" / "say \"hi\".png").string());
  EXPECT_EQ(ds.samples[2].room_name, "office");
  EXPECT_EQ(ds.samples[2].x, -0.1);
  EXPECT_EQ(ds.samples[2].y, 3.0);
}

TEST(Manifest, MalformedLinesGiveLineNumbers) {
  const fs::path root = test::temp_dir();
  touch_image(root / "a.png");
  struct Case {
    std::string text, needle;
  };
  const std::vector<Case> cases = {
      {"image,room,x\na.png,r,1\n", "lacks the column 'y'"},
      {"image,room,x,y\na.png,r,1,2\na.png,r,1\n", "m.csv:3: 3 fields"},
      {"image,room,x,y\na.png,r,1,zz\n", "m.csv:2: column 'y' is not a number: 'zz'"},
      {"image,room,x,y\n\"a.png,r,1,2\n", "m.csv:2: unterminated quoted field"},
      {"image,room,x,y\n\"a.png\"x,r,1,2\n", "m.csv:2: unexpected text after a closing quote"},
      {"image,room,x,y\nmissing.png,r,1,2\n", "m.csv:2: image"},
      {"image,room,x,y\na.png,,1,2\n", "m.csv:2: empty room name"},
      {"image,room,x,y\n", "lists no images"},
      {"", "is empty"},
      {"image,room,x,y,x\na.png,r,1,2,3\n", "appears twice"},
  };
  for (const auto& c : cases) {
    std::ofstream(root / "m.csv", std::ios::trunc) << c.text;
    try {
      load_manifest((root / "m.csv").string());
      ADD_FAILURE() << "expected DatasetError for:\n" << c.text;
    } catch (const DatasetError& e) {
      EXPECT_NE(std::string(e.what()).find(c.needle), std::string::npos) << e.what();
    }
  }
  // An unseen room against a training list names the room and the line's file.
  std::ofstream(root / "m.csv", std::ios::trunc) << "image,room,x,y\na.png,LAB-Z,1,2\n";
  const std::vector<std::string> rooms = {"CR-A", "KT-A"};
  try {
    load_manifest((root / "m.csv").string(), {.room_names = &rooms});
    FAIL() << "expected DatasetError";
  } catch (const DatasetError& e) {
    EXPECT_NE(std::string(e.what()).find("'LAB-Z'"), std::string::npos) << e.what();
  }
}

TEST(PlacesLst, SplitsAtTheLastSpace) {
  const auto e = parse_places_lst(
      "t1_x0_y0_a0.jpeg CR-A\r\n\n  my file t2_x1_y0_a0.jpeg   KT-A  \nomni_cam/t3_x2_y0_a0.jpeg\t2PO1-A\n", "p.lst");
  ASSERT_EQ(e.size(), 3u);
  EXPECT_EQ(e[0].file, "t1_x0_y0_a0.jpeg");
  EXPECT_EQ(e[0].room, "CR-A");
  EXPECT_EQ(e[1].file, "my file t2_x1_y0_a0.jpeg");
  EXPECT_EQ(e[1].room, "KT-A");
  EXPECT_EQ(e[2].file, "omni_cam/t3_x2_y0_a0.jpeg");
  EXPECT_EQ(e[2].room, "2PO1-A");
  try {
    parse_places_lst("a.jpeg CR-A\nlonely\n", "p.lst");
    FAIL() << "expected DatasetError";
  } catch (const DatasetError& err) {
    EXPECT_NE(std::string(err.what()).find("p.lst:2"), std::string::npos) << err.what();
  }
}

TEST(ColdSequence, LoadsInTimeOrderAndChecksFiles) {
  const fs::path seq = fs::path(test::temp_dir()) / "seq3_night2";
  touch_image(seq / "omni_cam" / "t2.5_x1_y0_a0.jpeg");
  touch_image(seq / "omni_cam" / "t1.5_x0_y0_a0.jpeg");
  touch_image(seq / "omni_cam" / "t9_x9_y9_a0.jpeg");  // not listed: left out
  fs::create_directories(seq / "localization");
  std::ofstream(seq / "localization" / "places.lst") << "t2.5_x1_y0_a0.jpeg KT-A\nt1.5_x0_y0_a0.jpeg CR-A\n";
  const ColdSequence s = load_cold_sequence(seq.string());
  ASSERT_EQ(s.frames.size(), 2u);
  EXPECT_EQ(s.frames[0].room, "CR-A");
  EXPECT_EQ(s.frames[1].pose.time, 2.5);
  EXPECT_EQ(condition_from_sequence_name(seq.string()), Condition::Night);
  EXPECT_EQ(condition_from_sequence_name("/x/seq1_Sunny1/"), Condition::Sunny);
  EXPECT_THROW(condition_from_sequence_name("/x/seq1_foggy1"), DatasetError);
  EXPECT_THROW(condition_from_sequence_name("/x/cloudy_to_sunny"), DatasetError);

  std::ofstream(seq / "localization" / "places.lst", std::ios::app) << "t7_x0_y0_a0.jpeg CR-A\n";
  try {
    load_cold_sequence(seq.string());
    FAIL() << "expected DatasetError";
  } catch (const DatasetError& e) {
    EXPECT_NE(std::string(e.what()).find("t7_x0_y0_a0.jpeg"), std::string::npos) << e.what();
  }
}

TEST(ColdSequence, CameraJsonRoundTrips) {
  const std::string dir = test::temp_dir();
  EXPECT_FALSE(read_camera_json(dir).has_value());
  OmniCameraGeometry g;
  g.center_x = 241.5;
  g.center_y = 238.25;
  g.inner_radius = 50;
  g.outer_radius = 226;
  g.first_column_deg = 90.3515625;
  g.clockwise = true;
  write_camera_json(dir, g);
  const auto r = read_camera_json(dir);
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->center_x, g.center_x);
  EXPECT_EQ(r->first_column_deg, g.first_column_deg);
  EXPECT_TRUE(r->clockwise);
  std::ofstream(fs::path(dir) / "camera.json", std::ios::trunc) << "{\"center_x\": 1}";
  EXPECT_THROW(read_camera_json(dir), DatasetError);
}

}  // namespace
}  // namespace omniloc
