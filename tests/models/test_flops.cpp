// The FLOP counter (models/flops.h) against torchvision: parameter counts exactly equal to
// sum(p.numel() for p in model.parameters()) and conv+linear MACs exactly equal to a forward-hook counter
// (out_elems * in/groups * kh * kw on every Conv2d and Linear; tests/python/ref_models2.py "count") for the
// six backbones of the paper at 3x128x512 and 3x96x160. These are integer counts: equality, no tolerance.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>

#include "layers/batch_norm.h"
#include "models/backbone.h"
#include "models/flops.h"
#include "test_util.h"

namespace omniloc {
namespace {

const std::vector<std::string> kSix = {"alexnet",           "resnet152",        "resnext101_64x4d",
                                       "mobilenet_v3_large", "efficientnet_v2_l", "convnext_large"};

nlohmann::json read_json(const std::string& path) {
  std::ifstream f(path);
  EXPECT_TRUE(f.good()) << path;
  return nlohmann::json::parse(f);
}

TEST(Flops, ParamsAndMacsEqualTorchvisionHooksForTheSix) {
  ASSERT_TRUE(test::have_torch());
  const std::string out = test::temp_dir() + "/counts.json";
  std::vector<std::string> args = {"count", out, "128x512,96x160"};
  args.insert(args.end(), kSix.begin(), kSix.end());
  test::run_python("ref_models2.py", args);
  const nlohmann::json ref = read_json(out);
  for (const auto& arch : kSix) {
    SCOPED_TRACE(arch);
    auto net = create_backbone(arch, 9);
    EXPECT_EQ(count_parameters(*net), ref[arch]["params"].get<int64_t>());
    for (const auto& [h, w] : std::vector<std::pair<int, int>>{{128, 512}, {96, 160}}) {
      const FlopReport r = analyze_flops(*net, {.batch = 1, .height = h, .width = w});
      EXPECT_EQ(r.params, ref[arch]["params"].get<int64_t>());
      EXPECT_EQ(r.macs, ref[arch]["macs"][std::to_string(h) + "x" + std::to_string(w)].get<int64_t>())
          << h << "x" << w;
      EXPECT_EQ(r.flops, 2 * r.macs);
      int64_t by_kind = 0, by_stage = 0, layer_sum = 0;
      for (const auto& [k, v] : r.macs_by_kind) by_kind += v;
      for (const auto& [k, v] : r.macs_by_stage) by_stage += v;
      for (const auto& l : r.layers) layer_sum += l.macs;
      EXPECT_EQ(by_kind, r.macs);
      EXPECT_EQ(by_stage, r.macs);
      EXPECT_EQ(layer_sum, r.macs);
    }
  }
}

// The paper's column (Cabrera et al., Table: 0.9 / 15.2 / 20.4 / 0.3 / 16.2 / 44.9 G at 3x128x512) is fvcore's
// count on a training-mode model; ours must round to the same printed digit.
TEST(Flops, FvcoreTrainModeCountRoundsToThePapersFigures) {
  const std::vector<double> paper = {0.9, 15.2, 20.4, 0.3, 16.2, 44.9};
  for (size_t i = 0; i < kSix.size(); ++i) {
    SCOPED_TRACE(kSix[i]);
    auto net = create_backbone(kSix[i], 9);
    const FlopReport r = analyze_flops(*net, {});
    EXPECT_NEAR(static_cast<double>(r.fvcore_train_macs) / 1e9, paper[i], 0.05);
    EXPECT_GT(r.fvcore_train_macs, r.macs);
    EXPECT_GE(r.fvcore_train_macs, r.fvcore_eval_macs);
  }
}

// The dry run must leave the model as it found it: mode, BN running statistics and counters, random stream.
TEST(Flops, DryRunRestoresTheModel) {
  auto net = create_backbone("mobilenet_v3_large", 9);
  net->eval();
  std::map<std::string, std::vector<float>> before;  // copies: state_dict() shares the storage
  for (const auto& [name, t] : net->state_dict()) before[name] = t.to_vector();
  const uint64_t next_random = Rng(net->random()).next_u64();
  const FlopReport r = analyze_flops(*net, {.batch = 2, .height = 64, .width = 96});
  ASSERT_EQ(before.size(), net->state_dict().size());
  EXPECT_FALSE(net->is_training());
  EXPECT_EQ(Rng(net->random()).next_u64(), next_random);
  for (const auto& [name, t] : net->state_dict()) EXPECT_EQ(t.to_vector(), before.at(name)) << name;
  EXPECT_EQ(r.input_shape, (Shape{2, 3, 64, 96}));
  EXPECT_GT(r.activation_bytes, 0);
  EXPECT_GT(r.peak_storage_bytes, 0);
  // Known kinds in MobileNetV3-L: pointwise, depthwise, SE and linear layers all present, no grouped conv.
  std::map<std::string, int64_t> kinds(r.macs_by_kind.begin(), r.macs_by_kind.end());
  EXPECT_GT(kinds["depthwise"], 0);
  EXPECT_GT(kinds["se"], 0);
  EXPECT_GT(kinds["linear"], 0);
  EXPECT_EQ(kinds["grouped"], 0);
}

TEST(Flops, CommandPrintsConventionAndJson) {
  std::string text;
  ASSERT_EQ(test::run_omniloc({"flops", "--arch", "efficientnet_v2_s", "--height", "64", "--width", "96"}, &text), 0)
      << text;
  EXPECT_NE(text.find("FLOPs = 2 x MACs"), std::string::npos) << text;
  std::string js;
  ASSERT_EQ(test::run_omniloc({"flops", "--arch", "convnext_tiny", "--json", "--layers", "--height", "64",
                               "--width", "96", "--classes", "4"}, &js), 0) << js;
  const auto j = nlohmann::json::parse(js);
  auto net = create_backbone("convnext_tiny", 4);
  const FlopReport r = analyze_flops(*net, {.batch = 1, .height = 64, .width = 96});
  EXPECT_EQ(j["params"].get<int64_t>(), r.params);
  EXPECT_EQ(j["macs"].get<int64_t>(), r.macs);
  EXPECT_EQ(j["flops"].get<int64_t>(), 2 * r.macs);
  EXPECT_EQ(j["fvcore_train_macs"].get<int64_t>(), r.fvcore_train_macs);
  EXPECT_TRUE(j.contains("by_kind") && j.contains("by_stage") && j.contains("activation_bytes"));
  EXPECT_EQ(j["layers"].size(), r.layers.size());
  std::string err;
  EXPECT_NE(test::run_omniloc({"flops", "--arch", "nope"}, &err), 0);
  EXPECT_NE(err.find("nope"), std::string::npos) << err;
  EXPECT_NE(test::run_omniloc({"flops", "--arch", "alexnet", "--height", "-3"}, &err), 0);
}

TEST(BenchModel, JsonReportsTimesAndMemory) {
  std::string js;
  ASSERT_EQ(test::run_omniloc({"bench", "--arch", "mobilenet_v3_small", "--height", "64", "--width", "96",
                               "--threads", "1", "--warmup", "1", "--runs", "3", "--json"}, &js), 0) << js;
  const auto j = nlohmann::json::parse(js);
  EXPECT_EQ(j["arch"], "mobilenet_v3_small");
  EXPECT_EQ(j["threads"].get<int>(), 1);
  EXPECT_EQ(j["times_ms"].size(), 3u);
  EXPECT_LE(j["min_ms"].get<double>(), j["median_ms"].get<double>());
  EXPECT_LE(j["median_ms"].get<double>(), j["max_ms"].get<double>());
  EXPECT_GT(j["min_ms"].get<double>(), 0.0);
  EXPECT_NEAR(j["gflops"].get<double>(), 2.0 * j["macs"].get<double>() / (j["median_ms"].get<double>() * 1e6),
              1e-6 * j["gflops"].get<double>());
  EXPECT_GT(j["peak_rss_mb"].get<double>(), 0.0);
  EXPECT_EQ(j["clock"], "wall");
  std::string err;
  EXPECT_NE(test::run_omniloc({"bench", "--arch", "alexnet", "--runs", "0"}, &err), 0);
}

// --cpu-time applies to the plain timing too, and says so.
TEST(BenchModel, CpuTimeClocksThePlainPasses) {
  std::string js;
  ASSERT_EQ(test::run_omniloc({"bench", "--arch", "mobilenet_v3_small", "--height", "64", "--width", "96",
                               "--threads", "1", "--warmup", "0", "--runs", "2", "--cpu-time", "--json"}, &js), 0)
      << js;
  const auto j = nlohmann::json::parse(js);
  EXPECT_EQ(j["clock"], "process_cpu");
  EXPECT_EQ(j["times_ms"].size(), 2u);
  EXPECT_GT(j["min_ms"].get<double>(), 0.0);
}

// --profile --json: every conv and linear layer with its MACs (summing to the FLOP counter's total) and a time.
TEST(BenchModel, ProfileJsonListsEveryLayer) {
  std::string js;
  ASSERT_EQ(test::run_omniloc({"bench", "--arch", "mobilenet_v3_small", "--height", "64", "--width", "96",
                               "--threads", "1", "--warmup", "0", "--runs", "2", "--profile", "--cpu-time",
                               "--json"},
                              &js),
            0)
      << js;
  const auto j = nlohmann::json::parse(js);
  EXPECT_EQ(j["clock"], "process_cpu");
  int64_t macs = 0, convs = 0;
  for (const auto& l : j["layers"]) {
    macs += l["macs"].get<int64_t>();
    if (l["type"] == "Conv2d") ++convs;
    EXPECT_GE(l["median_ms"].get<double>(), 0.0);
  }
  EXPECT_EQ(macs, j["macs"].get<int64_t>());
  EXPECT_EQ(convs, 52);  // mobilenet_v3_small's Conv2d modules (torchvision), each run once
}

// --winograd on (the default), lean and off are reported as run; anything else is refused, naming the choices.
TEST(BenchModel, WinogradModesReportedAndABadOneRefused) {
  for (const std::string mode : {"", "on", "lean", "off"}) {
    std::vector<std::string> args = {"bench", "--arch", "resnet18", "--height", "64", "--width", "96",
                                     "--threads", "1", "--warmup", "0", "--runs", "1", "--json"};
    if (!mode.empty()) args.insert(args.end(), {"--winograd", mode});
    std::string js;
    ASSERT_EQ(test::run_omniloc(args, &js), 0) << js;
    EXPECT_EQ(nlohmann::json::parse(js)["winograd"], mode.empty() ? "on" : mode);
  }
  std::string err;
  EXPECT_NE(test::run_omniloc({"bench", "--arch", "resnet18", "--winograd", "sometimes"}, &err), 0);
  EXPECT_NE(err.find("lean"), std::string::npos) << err;
}

}  // namespace
}  // namespace omniloc
