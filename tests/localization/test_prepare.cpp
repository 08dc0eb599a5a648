// `omniloc prepare` on `omniloc synth --small` output, and the spacing selection on its own.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>

#include "common/test_util.h"
#include "imaging/image.h"
#include "localization/cold_sequence.h"
#include "localization/dataset.h"
#include "localization/prepare.h"

namespace omniloc {
namespace {

namespace fs = std::filesystem;

TEST(SpacingSelection, GreedyKeepsAndMidpointValidation) {
  std::vector<Pose> line;
  for (int i = 0; i < 31; ++i) line.push_back({double(i), 0.07 * i, 0, 0});
  const SpacingSelection s = select_by_spacing(line, 0.2);
  // 0.07 m steps: the third step is the first at >= 0.2 m (0.21), so every third frame is kept.
  const std::vector<size_t> expect_train = {0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30};
  EXPECT_EQ(s.train, expect_train);
  // Between 0 (x 0) and 3 (x 0.21) the midpoint is 0.105: frames 1 (0.07) and 2 (0.14) are equally near
  // (0.035 each, up to rounding); either is right, and it must be one of them.
  ASSERT_EQ(s.validation.size(), expect_train.size() - 1);
  for (size_t k = 0; k < s.validation.size(); ++k) {
    EXPECT_GT(s.validation[k], s.train[k]);
    EXPECT_LT(s.validation[k], s.train[k + 1]);
  }
  // A robot standing still: one frame kept, nothing between.
  const std::vector<Pose> still(5, Pose{0, 1, 1, 0});
  EXPECT_EQ(select_by_spacing(still, 0.2).train.size(), 1u);
  EXPECT_THROW(select_by_spacing(line, 0.0), std::invalid_argument);
}

// One synthetic building and one prepared dataset for the whole suite (rendering is the slow part).
class PrepareOnSynth : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::path(OMNILOC_TEST_TMP) / "PrepareOnSynth";
    fs::remove_all(root_);
    fs::create_directories(root_);
    std::string out;
    synth_rc_ = test::run_omniloc({"synth", "--out", (root_ / "raw").string(), "--small", "--seed", "3"}, &out);
    synth_output_ = out;
    prepare_rc_ = test::run_omniloc({"prepare", "--train", (root_ / "raw" / "seq1_cloudy1").string(), "--test",
                                     (root_ / "raw" / "seq1_cloudy2").string(),
                                     (root_ / "raw" / "seq1_night1").string(),
                                     (root_ / "raw" / "seq1_sunny1").string(), "--out",
                                     (root_ / "prepared").string(), "--spacing", std::to_string(kSpacing)},
                                    &out);
    prepare_output_ = out;
  }
  void SetUp() override {
    ASSERT_EQ(synth_rc_, 0) << synth_output_;
    ASSERT_EQ(prepare_rc_, 0) << prepare_output_;
  }
  static std::vector<Sample> by_time(std::vector<Sample> s) {
    std::sort(s.begin(), s.end(), [](const Sample& a, const Sample& b) { return a.time < b.time; });
    return s;
  }
  static std::set<std::string> basenames(const Dataset& d) {
    std::set<std::string> out;
    for (const auto& s : d.samples) out.insert(fs::path(s.path).filename().string());
    return out;
  }
  static constexpr double kSpacing = 0.5;  // --small's training run steps 0.2 m
  static inline fs::path root_;
  static inline int synth_rc_ = -1, prepare_rc_ = -1;
  static inline std::string synth_output_, prepare_output_;
};

TEST_F(PrepareOnSynth, TrainingRespectsSpacingAndValidationIsDisjoint) {
  const Dataset train = load_dataset((root_ / "prepared" / "TrainingBaseline").string());
  EXPECT_EQ(train.room_names, kFreiburgRooms);
  const auto kept = by_time(train.samples);
  ASSERT_GT(kept.size(), 50u);
  for (size_t i = 1; i < kept.size(); ++i)
    EXPECT_GE(std::hypot(kept[i].x - kept[i - 1].x, kept[i].y - kept[i - 1].y), kSpacing * 0.99)
        << kept[i - 1].path << " -> " << kept[i].path;
  const Dataset val = load_dataset((root_ / "prepared" / "Validation").string(), {.room_names = &train.room_names});
  const auto t = basenames(train), v = basenames(val);
  std::vector<std::string> both;
  std::set_intersection(t.begin(), t.end(), v.begin(), v.end(), std::back_inserter(both));
  EXPECT_TRUE(both.empty()) << both.size() << " images in both, e.g. " << (both.empty() ? "" : both[0]);
  // One validation frame between each two kept ones, except where the robot took no frame in between.
  EXPECT_GE(val.samples.size(), kept.size() * 8 / 10);
  EXPECT_LE(val.samples.size(), kept.size() - 1);
  // All of them come from the training run.
  const auto train_run = load_cold_sequence((root_ / "raw" / "seq1_cloudy1").string());
  std::set<std::string> run_names;
  for (const auto& f : train_run.frames) run_names.insert(fs::path(f.image_path).filename().string());
  for (const auto& n : t) EXPECT_TRUE(run_names.count(n)) << n;
  for (const auto& n : v) EXPECT_TRUE(run_names.count(n)) << n;
}

TEST_F(PrepareOnSynth, TestRunsAreRoutedByConditionWithEveryFrame) {
  const Dataset train = load_dataset((root_ / "prepared" / "TrainingBaseline").string());
  const std::vector<std::pair<std::string, std::string>> routes = {
      {"seq1_cloudy2", "TestCloudy"}, {"seq1_night1", "TestNight"}, {"seq1_sunny1", "TestSunny"}};
  for (const auto& [seq, split] : routes) {
    const auto run = load_cold_sequence((root_ / "raw" / seq).string());
    const Dataset test = load_dataset((root_ / "prepared" / split).string(), {.room_names = &train.room_names});
    EXPECT_EQ(test.samples.size(), run.frames.size()) << split;
    std::set<std::string> names;
    for (const auto& f : run.frames) names.insert(fs::path(f.image_path).filename().string());
    EXPECT_EQ(basenames(test), names) << split;
    // The room folder an image lands in is the room places.lst gives it.
    std::map<std::string, std::string> room_of;
    for (const auto& f : run.frames) room_of[fs::path(f.image_path).filename().string()] = f.room;
    for (const auto& s : test.samples) EXPECT_EQ(s.room_name, room_of[fs::path(s.path).filename().string()]);
  }
  EXPECT_NE(prepare_output_.find("TestSunny"), std::string::npos) << prepare_output_;
}

TEST_F(PrepareOnSynth, UnwrappedImagesMatchTheRenderersPanoramas) {
  const Dataset night = load_dataset((root_ / "prepared" / "TestNight").string());
  double total = 0;
  int n = 0;
  for (size_t i = 0; i < night.samples.size(); i += night.samples.size() / 8) {
    const auto& s = night.samples[i];
    const Image got = read_image(s.path);
    const Image want = read_image((root_ / "raw" / "seq1_night1" / "pano" / fs::path(s.path).filename()).string());
    ASSERT_EQ(got.width, 512);
    ASSERT_EQ(got.height, 128);
    ASSERT_EQ(want.pixels.size(), got.pixels.size());
    double sum = 0;
    for (size_t k = 0; k < got.pixels.size(); ++k) sum += std::abs(int(got.pixels[k]) - int(want.pixels[k]));
    total += sum / got.pixels.size();
    ++n;
  }
  std::printf("mean |prepared - renderer panorama| over %d night images: %.2f levels\n", n, total / n);
  // Two bilinear resamplings, two JPEG encodings and the night's sensor noise (sigma 4 levels, averaged
  // down by the bilinear taps); a wrong centre or orientation gives tens of levels.
  EXPECT_LT(total / n, 8.0);
}

TEST_F(PrepareOnSynth, EstimatedMirrorCircleMatchesCameraJson) {
  for (const char* seq : {"seq1_cloudy1", "seq1_night1", "seq1_sunny1"}) {
    const auto run = load_cold_sequence((root_ / "raw" / seq).string());
    const auto camera = read_camera_json(run.dir);
    ASSERT_TRUE(camera.has_value());
    PrepareOptions o;
    o.estimate_circle = true;
    std::string source;
    const UnwrapParams p = unwrap_params_for(run, o, &source);
    EXPECT_EQ(source, "estimated");
    // 1.5 px: well under one panorama column at the outer radius (2 pi 226 / 512 = 2.8 px).
    EXPECT_NEAR(p.center_x, camera->center_x, 1.5) << seq;
    EXPECT_NEAR(p.center_y, camera->center_y, 1.5) << seq;
    EXPECT_NEAR(p.outer_radius, camera->outer_radius, 1.5) << seq;
  }
}

TEST_F(PrepareOnSynth, SynthIsDeterministicForASeed) {
  std::string out;
  const fs::path again = root_ / "again";
  ASSERT_EQ(test::run_omniloc({"synth", "--out", again.string(), "--small", "--seed", "3", "--no-pano"}, &out), 0)
      << out;
  for (const char* seq : {"seq1_cloudy2", "seq1_sunny1"}) {
    const auto a = load_cold_sequence((root_ / "raw" / seq).string());
    const auto b = load_cold_sequence((again / seq).string());
    ASSERT_EQ(a.frames.size(), b.frames.size());
    for (size_t i = 0; i < a.frames.size(); i += 7) {
      EXPECT_EQ(test::read_file_bytes(a.frames[i].image_path), test::read_file_bytes(b.frames[i].image_path))
          << a.frames[i].image_path;
    }
    EXPECT_EQ(test::read_file_bytes((root_ / "raw" / seq / "localization" / "places.lst").string()),
              test::read_file_bytes((again / seq / "localization" / "places.lst").string()));
  }
}

TEST_F(PrepareOnSynth, ErrorsNameTheProblem) {
  std::string out;
  // A test run whose folder name has no condition word.
  fs::create_directories(root_ / "odd");
  fs::copy(root_ / "raw" / "seq1_night1", root_ / "odd" / "seq1_foggy1", fs::copy_options::recursive);
  EXPECT_NE(test::run_omniloc({"prepare", "--train", (root_ / "raw" / "seq1_cloudy1").string(), "--test",
                               (root_ / "odd" / "seq1_foggy1").string(), "--out", (root_ / "odd_out").string()},
                              &out),
            0);
  EXPECT_NE(out.find("seq1_foggy1"), std::string::npos) << out;
  // Writing over an existing prepared dataset needs --overwrite.
  EXPECT_NE(test::run_omniloc({"prepare", "--train", (root_ / "raw" / "seq1_cloudy1").string(), "--test",
                               (root_ / "raw" / "seq1_night1").string(), "--out", (root_ / "prepared").string(),
                               "--spacing", std::to_string(kSpacing)},
                              &out),
            0);
  EXPECT_NE(out.find("--overwrite"), std::string::npos) << out;
  // A test room the training run never saw.
  fs::copy(root_ / "raw" / "seq1_night1", root_ / "odd" / "seq9_night1", fs::copy_options::recursive);
  std::ofstream(root_ / "odd" / "seq9_night1" / "localization" / "places.lst", std::ios::app)
      << fs::path(load_cold_sequence((root_ / "raw" / "seq1_night1").string()).frames[0].image_path).filename().string()
      << "x LAB-Z\n";
  fs::copy_file(load_cold_sequence((root_ / "raw" / "seq1_night1").string()).frames[0].image_path,
                root_ / "odd" / "seq9_night1" / "omni_cam" /
                    (fs::path(load_cold_sequence((root_ / "raw" / "seq1_night1").string()).frames[0].image_path)
                         .filename()
                         .string() +
                     "x"));
  EXPECT_NE(test::run_omniloc({"prepare", "--train", (root_ / "raw" / "seq1_cloudy1").string(), "--test",
                               (root_ / "odd" / "seq9_night1").string(), "--out", (root_ / "odd_out2").string()},
                              &out),
            0);
  EXPECT_NE(out.find("LAB-Z"), std::string::npos) << out;
}

}  // namespace
}  // namespace omniloc
