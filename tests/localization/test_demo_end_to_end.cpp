// The README's main job end to end, at the --small settings: synth, prepare, train, map, eval, report; then the
// map and localize commands on its outputs, the refusal of a map built with another model, and the embedding
// example. The model is trained for 3 epochs only, so the assertions are on the pipeline (every output
// present and consistent, numbers in range), not on accuracy; the full demo's accuracy is in docs/.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "localization/visual_map.h"
#include "test_util.h"

namespace omniloc {
namespace {

namespace fs = std::filesystem;

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(DemoEndToEnd, SmallRunProducesEveryOutputAndTheCommandsAgree) {
  const fs::path out = test::temp_dir();
  std::string log;
  ASSERT_EQ(test::run_omniloc({"demo", "--small", "--out", out.string()}, &log), 0) << log;
  EXPECT_NE(log.find("report: "), std::string::npos) << log;

  // results.json: every condition and "all", with the documented fields in range.
  const auto results = nlohmann::json::parse(read_text(out / "eval" / "results.json"));
  for (const char* c : {"TestCloudy", "TestNight", "TestSunny", "all"}) {
    ASSERT_TRUE(results.contains(c)) << c;
    const auto& r = results[c];
    EXPECT_GE(r["room_accuracy"].get<double>(), 0.0);
    EXPECT_LE(r["room_accuracy"].get<double>(), 1.0);
    EXPECT_GE(r["mae_m"].get<double>(), 0.0);
    EXPECT_GE(r["rmse_m"].get<double>(), r["mae_m"].get<double>() - 1e-9);  // RMSE >= MAE always
    EXPECT_LE(r["median_m"].get<double>(), r["p95_m"].get<double>() + 1e-9);
    EXPECT_GT(r["mean_ms"].get<double>(), 0.0);
    EXPECT_GT(r["count"].get<int>(), 0);
  }
  EXPECT_EQ(results["all"]["count"].get<int>(), results["TestCloudy"]["count"].get<int>() +
                                                    results["TestNight"]["count"].get<int>() +
                                                    results["TestSunny"]["count"].get<int>());

  // errors.csv: the box plots' data, one row per query, the documented columns first.
  std::ifstream errors(out / "eval" / "errors.csv");
  std::string header, line;
  std::getline(errors, header);
  EXPECT_EQ(header.rfind("condition,image,true_room,pred_room,true_x,true_y,est_x,est_y,error_m", 0), 0u) << header;
  int rows = 0;
  while (std::getline(errors, line)) rows += !line.empty();
  EXPECT_EQ(rows, results["all"]["count"].get<int>());

  const std::string html = read_text(out / "eval" / "report.html");
  for (const char* part : {"<svg", "Room confusion matrix", "Floor plan", "Worst queries", "data:image/jpeg;base64"})
    EXPECT_NE(html.find(part), std::string::npos) << part;

  // `omniloc localize --json` on one test image agrees with the map and names a room.
  const fs::path sunny = out / "data" / "TestSunny";
  fs::path query;
  for (const auto& room : fs::directory_iterator(sunny))
    for (const auto& f : fs::directory_iterator(room.path())) {
      query = f.path();
      break;
    }
  ASSERT_FALSE(query.empty());
  const std::string model = (out / "model.safetensors").string(), map = (out / "map.safetensors").string();
  std::string loc;
  ASSERT_EQ(test::run_omniloc({"localize", "--model", model, "--map", map, "--json", query.string()}, &loc), 0) << loc;
  const auto j = nlohmann::json::parse(loc.substr(loc.find('{')));
  EXPECT_FALSE(j["room"].get<std::string>().empty());
  EXPECT_GE(j["probability"].get<double>(), 0.0);
  const VisualMap vm = VisualMap::load(map);
  bool found = false;
  for (const auto& e : vm.entries()) found |= e.image == j["map_image"].get<std::string>() && e.x == j["x"].get<float>();
  EXPECT_TRUE(found) << "the estimate is not a map image's position";
  // --winograd is accepted here as on infer and bench (MobileNetV3 has no Winograd layer: the same answer).
  std::string lean;
  ASSERT_EQ(test::run_omniloc({"localize", "--model", model, "--map", map, "--json", "--winograd", "lean",
                               query.string()}, &lean), 0) << lean;
  EXPECT_EQ(nlohmann::json::parse(lean.substr(lean.find('{')))["map_image"], j["map_image"]);
  // --int8-linear too: the classifier on INT8 weights (the descriptor comes before it), the same room here.
  std::string int8;
  ASSERT_EQ(test::run_omniloc({"localize", "--model", model, "--map", map, "--json", "--int8-linear",
                               query.string()}, &int8), 0) << int8;
  EXPECT_EQ(nlohmann::json::parse(int8.substr(int8.find('{')))["room"], j["room"]);

  // A map whose recorded model differs is refused, naming the problem.
  VisualMap other(vm.arch(), "0000000000000000", vm.descriptor_size(), vm.room_names());
  for (size_t i = 0; i < vm.size(); ++i) other.add(vm.entries()[i], vm.descriptor(i));
  const std::string other_map = (out / "other_map.safetensors").string();
  other.save(other_map);
  std::string refused;
  EXPECT_NE(test::run_omniloc({"localize", "--model", model, "--map", other_map, query.string()}, &refused), 0);
  EXPECT_NE(refused.find("another model"), std::string::npos) << refused;

  // The embedding example, built beside the CLI, localizes the same image.
  const fs::path example = fs::path(OMNILOC_BIN).parent_path() / "omniloc_robot_example";
  std::string ex;
  FILE* p = popen(("'" + example.string() + "' '" + model + "' '" + map + "' '" + query.string() + "' 2>&1").c_str(), "r");
  ASSERT_NE(p, nullptr);
  char buf[512];
  while (fgets(buf, sizeof buf, p)) ex += buf;
  EXPECT_EQ(pclose(p), 0) << ex;
  EXPECT_NE(ex.find(j["room"].get<std::string>()), std::string::npos) << ex;
}

TEST(DemoEndToEnd, BadArgumentsAndMissingInputsFailClearly) {
  std::string out;
  EXPECT_EQ(test::run_omniloc({"demo", "--bogus"}, &out), 2);
  EXPECT_NE(out.find("unknown option --bogus"), std::string::npos) << out;
  EXPECT_EQ(test::run_omniloc({"eval", "--model", "/nonexistent/m.safetensors", "--map", "/nonexistent/map",
                               "--data", "/nonexistent", "--out", test::temp_dir()},
                              &out),
            1);
  EXPECT_NE(out.find("/nonexistent/m.safetensors"), std::string::npos) << out;
  EXPECT_EQ(test::run_omniloc({"train", "--data", "/nonexistent", "--scratch", "--arch", "mobilenet_v3_large",
                               "--out", test::temp_dir() + "/m.safetensors"},
                              &out),
            1);
  EXPECT_NE(out.find("/nonexistent"), std::string::npos) << out;
  EXPECT_EQ(test::run_omniloc({"train", "--data", "/x", "--out", "m.safetensors"}, &out), 2);
  EXPECT_NE(out.find("--init"), std::string::npos) << out;
}

}  // namespace
}  // namespace omniloc
