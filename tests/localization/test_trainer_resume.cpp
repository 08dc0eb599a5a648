// The trainer's promises on a tiny dataset written here: a run stopped after an epoch and resumed from its
// checkpoint ends bit for bit where an uninterrupted run ends; the same seed gives the same result; the best
// epoch's weights are what comes back; BN recalibration replaces the running statistics by the training set's.
#include <gtest/gtest.h>

#include <filesystem>

#include "engine/random.h"
#include "imaging/image.h"
#include "layers/batch_norm.h"
#include "localization/dataset.h"
#include "localization/trainer.h"
#include "test_util.h"

namespace omniloc {
namespace {

namespace fs = std::filesystem;

// Two rooms, six images each: room 0 reddish, room 1 bluish, with noise, named by pose.
std::vector<LabeledImage> write_set(const fs::path& dir, uint64_t seed) {
  Rng rng(seed);
  std::vector<LabeledImage> out;
  for (int room = 0; room < 2; ++room) {
    fs::create_directories(dir / ("room" + std::to_string(room)));
    for (int i = 0; i < 6; ++i) {
      Image img = Image::blank(64, 32);
      for (size_t p = 0; p < img.pixels.size(); p += 3) {
        const int base = room == 0 ? 160 : 60;
        img.pixels[p] = static_cast<uint8_t>(base + rng.uniform_int(60));
        img.pixels[p + 1] = static_cast<uint8_t>(80 + rng.uniform_int(60));
        img.pixels[p + 2] = static_cast<uint8_t>(220 - base + rng.uniform_int(60));
      }
      const fs::path f = dir / ("room" + std::to_string(room)) /
                         pose_filename({static_cast<double>(i), 0.5 * i, 1.0 * room, 0.0}, ".png");
      write_png(f.string(), img);
      out.push_back({f.string(), room});
    }
  }
  return out;
}

TrainOptions tiny_options(const fs::path& dir) {
  TrainOptions o;
  o.epochs = 3;
  o.batch_size = 4;
  o.lr = 0.01f;
  o.seed = 5;
  o.loader.height = 32;
  o.loader.width = 64;
  o.stop_at_full_accuracy = false;
  o.checkpoint_path = (dir / "ckpt.safetensors").string();
  o.log_path = (dir / "log.jsonl").string();
  return o;
}

std::vector<float> all_weights(Backbone& net) {
  std::vector<float> v;
  for (auto& [name, t] : net.named_tensors()) {
    const auto x = t->to_vector();
    v.insert(v.end(), x.begin(), x.end());
  }
  return v;
}

TEST(Trainer, ResumedRunEqualsUninterruptedRunBitForBit) {
  const fs::path dir = test::temp_dir();
  const auto train = write_set(dir / "train", 1), val = write_set(dir / "val", 2);

  auto a = create_backbone("mobilenet_v3_small", 2);
  a->reset_parameters(3);
  TrainOptions oa = tiny_options(dir / "a");
  fs::create_directories(dir / "a");
  const TrainResult ra = train_classifier(*a, train, val, oa);
  ASSERT_TRUE(ra.finished);
  ASSERT_EQ(ra.history.size(), 3u);

  auto b = create_backbone("mobilenet_v3_small", 2);
  b->reset_parameters(3);
  TrainOptions ob = tiny_options(dir / "b");
  fs::create_directories(dir / "b");
  ob.max_epochs_this_run = 1;  // "crash" after the first epoch's checkpoint
  const TrainResult rb1 = train_classifier(*b, train, val, ob);
  EXPECT_FALSE(rb1.finished);
  ASSERT_TRUE(fs::exists(ob.checkpoint_path));

  auto c = create_backbone("mobilenet_v3_small", 2);
  c->reset_parameters(99);  // deliberately different: everything must come from the checkpoint
  ob.max_epochs_this_run = -1;
  ob.resume = true;
  const TrainResult rc = train_classifier(*c, train, val, ob);
  ASSERT_TRUE(rc.finished);
  ASSERT_EQ(rc.history.size(), 3u);
  for (size_t e = 0; e < 3; ++e) {
    EXPECT_EQ(rc.history[e].train_loss, ra.history[e].train_loss) << "epoch " << e + 1;
    EXPECT_EQ(rc.history[e].val_accuracy, ra.history[e].val_accuracy) << "epoch " << e + 1;
  }
  EXPECT_EQ(rc.best_epoch, ra.best_epoch);
  EXPECT_EQ(all_weights(*c), all_weights(*a));
}

TEST(Trainer, LearnsTheTwoRoomsAndKeepsTheBestEpoch) {
  const fs::path dir = test::temp_dir();
  const auto train = write_set(dir / "train", 1), val = write_set(dir / "val", 2);
  auto net = create_backbone("mobilenet_v3_small", 2);
  net->reset_parameters(3);
  TrainOptions o = tiny_options(dir);
  o.epochs = 6;
  std::vector<EpochRecord> seen;
  const TrainResult r = train_classifier(*net, train, val, o, {}, [&](const EpochRecord& e) { seen.push_back(e); });
  ASSERT_EQ(seen.size(), r.history.size());
  double best = -1;
  int best_epoch = 0;
  for (const auto& e : r.history)
    if (e.val_accuracy > best) best = e.val_accuracy, best_epoch = e.epoch;
  EXPECT_EQ(r.best_epoch, best_epoch);
  EXPECT_DOUBLE_EQ(r.best_val_accuracy, best);
  // Colour alone separates the rooms: a working loop must get there within six epochs on 12 images.
  EXPECT_GE(r.best_val_accuracy, 0.99);
  // The returned network is the best epoch's: evaluating it again gives the recorded accuracy.
  BatchLoader loader(val, o.loader);
  EXPECT_DOUBLE_EQ(evaluate_classifier(*net, loader, 4).accuracy, best);
}

TEST(Trainer, RecalibrationSetsRunningStatisticsFromTheTrainingSet) {
  const fs::path dir = test::temp_dir();
  const auto train = write_set(dir / "train", 1);
  auto net = create_backbone("mobilenet_v3_small", 2);
  net->reset_parameters(3);
  BatchNorm2d* first = nullptr;
  for (auto& [name, m] : net->named_modules())
    if (!first) first = dynamic_cast<BatchNorm2d*>(m);
  ASSERT_NE(first, nullptr);
  first->running_mean.fill_(123.0f);
  LoaderOptions lo;
  lo.height = 32;
  lo.width = 64;
  BatchLoader loader(train, lo);
  recalibrate_batch_norm(*net, loader, 4);
  // The stale value is gone, and the momentum is back to the architecture's.
  for (float v : first->running_mean.to_vector()) EXPECT_LT(std::fabs(v), 50.0f);
  EXPECT_FLOAT_EQ(first->config().momentum, 0.01f);
  // Twice over the same data gives the same statistics: a cumulative average, not a moving one.
  const auto once = first->running_var.to_vector();
  recalibrate_batch_norm(*net, loader, 4);
  const auto twice = first->running_var.to_vector();
  ASSERT_EQ(once.size(), twice.size());
  for (size_t i = 0; i < once.size(); ++i) EXPECT_NEAR(once[i], twice[i], 1e-5f * (1 + std::fabs(once[i])));
}

TEST(Trainer, BadInputsAreClearErrors) {
  const fs::path dir = test::temp_dir();
  auto net = create_backbone("mobilenet_v3_small", 2);
  TrainOptions o = tiny_options(dir);
  EXPECT_THROW(train_classifier(*net, {}, {{"x.png", 0}}, o), std::invalid_argument);
  try {
    train_classifier(*net, {{"a.png", 5}}, {{"x.png", 0}}, o);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("a.png"), std::string::npos) << e.what();
  }
  try {
    train_classifier(*net, {{(dir / "missing.png").string(), 0}}, {{(dir / "missing.png").string(), 0}}, o);
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("missing.png"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace omniloc
