// `omniloc bench train`: the timing of the trainer's step. Tests never judge times; they check the report is
// complete and consistent (times finite and positive, min <= median <= max, the loss finite, peak memory at
// least the weights, the parameter count torchvision's resnet18 has with 9 classes), the --profile split and
// per-op backward sums present, and bad arguments refused.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "test_util.h"

namespace omniloc {
namespace {

bool positive_finite(const nlohmann::json& v) {
  return v.is_number() && std::isfinite(v.get<double>()) && v.get<double>() > 0.0;
}

TEST(BenchTrain, JsonReportsStepTimesAndMemory) {
  std::string js;
  ASSERT_EQ(test::run_omniloc({"bench", "train", "--arch", "resnet18", "--height", "32", "--width", "64", "--batch",
                               "2", "--threads", "1", "--warmup", "0", "--runs", "2", "--json", "--profile"},
                              &js),
            0)
      << js;
  const auto j = nlohmann::json::parse(js);
  EXPECT_EQ(j["arch"], "resnet18");
  EXPECT_EQ(j["batch"].get<int>(), 2);
  EXPECT_EQ(j["runs"].get<int>(), 2);
  EXPECT_EQ(j["times_s"].size(), 2u);
  // torchvision's resnet18: 11,176,512 parameters before the classifier, + 512 x 9 + 9 for 9 classes.
  EXPECT_EQ(j["params"].get<int64_t>(), 11176512 + 512 * 9 + 9);
  for (const char* key : {"min_s", "median_s", "max_s", "cpu_median_s", "images_per_s", "peak_rss_mb",
                          "storage_peak_mb", "weights_mb", "forward_s", "backward_s"})
    EXPECT_TRUE(positive_finite(j[key])) << key << " = " << j[key];
  EXPECT_LE(j["min_s"].get<double>(), j["median_s"].get<double>());
  EXPECT_LE(j["median_s"].get<double>(), j["max_s"].get<double>());
  EXPECT_TRUE(std::isfinite(j["loss_first"].get<double>()));
  EXPECT_TRUE(std::isfinite(j["loss_last"].get<double>()));
  // The step holds the weights, their gradients and the momentum buffers: at least 3 x the weights live.
  EXPECT_GE(j["peak_rss_mb"].get<double>(), j["weights_mb"].get<double>());
  EXPECT_GE(j["storage_peak_mb"].get<double>(), 3.0 * j["weights_mb"].get<double>());
  EXPECT_GE(j["optimizer_s"].get<double>(), 0.0);
  // The backward pass by op: resnet18's tape has 20 convolutions, 20 batch norms, the linear layer, ...
  std::map<std::string, int64_t> count;
  double by_op_total = 0;
  for (const auto& op : j["backward_by_op"]) {
    count[op["op"]] = op["count"].get<int64_t>();
    by_op_total += op["seconds"].get<double>();
  }
  EXPECT_EQ(count["conv2d"], 20);
  // Its 20 batch norms: the stem's and each block's first with their ReLU (9), each block's second with the sum
  // and the ReLU (8), the three downsamples' alone; so no separate ReLU or add is left on the tape.
  EXPECT_EQ(count["batch_norm_relu"], 9);
  EXPECT_EQ(count["batch_norm_add_relu"], 8);
  EXPECT_EQ(count["batch_norm"], 3);
  EXPECT_EQ(count.count("relu"), 0u);
  EXPECT_EQ(count.count("add"), 0u);
  EXPECT_EQ(count["linear"], 1);
  EXPECT_EQ(count["cross_entropy"], 1);
  EXPECT_LE(by_op_total, j["backward_s"].get<double>() * 1.5 + 1e-3);  // medians vs sums: loose, not above
  EXPECT_FALSE(j["backward_top"].empty());
}

TEST(BenchTrain, RefusesBadArguments) {
  std::string err;
  EXPECT_NE(test::run_omniloc({"bench", "train", "--arch", "resnet18", "--batch", "1"}, &err), 0);
  EXPECT_NE(err.find("--batch"), std::string::npos) << err;
  EXPECT_NE(test::run_omniloc({"bench", "train", "--arch", "resnet18", "--runs", "0"}, &err), 0);
  EXPECT_NE(test::run_omniloc({"bench", "train", "--arch", "no_such_net"}, &err), 0);
  EXPECT_NE(err.find("no_such_net"), std::string::npos) << err;
  EXPECT_NE(test::run_omniloc({"bench", "train", "--arch", "resnet18", "--bogus", "1"}, &err), 0);
  EXPECT_NE(test::run_omniloc({"bench", "train"}, &err), 0);
}

}  // namespace
}  // namespace omniloc
