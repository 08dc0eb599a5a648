// `omniloc bench localize`: the per-query timing of the hierarchical localization (network + search), with
// random weights and a random map. Tests never judge times; they check the report is complete and
// consistent (every time positive, the total's median not below its minimum nor far below the network's), the map and descriptor
// sizes as asked and as the backbone defines, and bad arguments refused.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "test_util.h"

namespace omniloc {
namespace {

TEST(BenchLocalize, JsonReportsNetworkAndSearchTimes) {
  std::string js;
  ASSERT_EQ(test::run_omniloc({"bench", "localize", "--arch", "mobilenet_v3_small", "--height", "64", "--width",
                               "96", "--map-size", "50", "--rooms", "5", "--threads", "1", "--warmup", "1",
                               "--runs", "3", "--json"},
                              &js),
            0)
      << js;
  const auto j = nlohmann::json::parse(js);
  EXPECT_EQ(j["arch"], "mobilenet_v3_small");
  EXPECT_EQ(j["map_size"].get<int>(), 50);
  EXPECT_EQ(j["rooms"].get<int>(), 5);
  EXPECT_EQ(j["descriptor_size"].get<int>(), 576);  // torchvision's mobilenet_v3_small avgpool output
  const double net = j["network_median_ms"], search = j["search_median_ms"], total = j["median_ms"];
  EXPECT_GT(net, 0.0);
  EXPECT_GE(search, 0.0);
  EXPECT_GE(total, j["min_ms"].get<double>());
  EXPECT_GE(total, net * 0.5);  // a median of sums is not the sum of medians, but not far below a part
  std::string err;
  EXPECT_NE(test::run_omniloc({"bench", "localize", "--arch", "alexnet", "--map-size", "0"}, &err), 0);
  EXPECT_NE(test::run_omniloc({"bench", "localize", "--arch", "no_such_net"}, &err), 0);
  EXPECT_NE(err.find("no_such_net"), std::string::npos) << err;
}

}  // namespace
}  // namespace omniloc
