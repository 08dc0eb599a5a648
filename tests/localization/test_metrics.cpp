#include <gtest/gtest.h>

#include <cmath>

#include "localization/metrics.h"
#include "localization/report.h"

namespace omniloc {
namespace {

QueryRecord record(double err, bool room_ok, double ms = 1.0) {
  QueryRecord r;
  r.true_room = "A";
  r.pred_room = room_ok ? "A" : "B";
  r.error_m = err;
  r.est_x = err;  // true at the origin: the error is the estimate's x
  r.network_ms = ms;
  r.search_ms = 0.5 * ms;
  return r;
}

// Hand-computed: errors 0..4 have mean 2, population variance 2, mean square 6; numpy's linear percentile gives
// p95 = 3.8. Exact in double, so the tolerance is a few ulps.
TEST(ErrorStats, MatchHandComputedValues) {
  std::vector<QueryRecord> rs;
  for (int i = 0; i < 5; ++i) rs.push_back(record(i, i != 4, 2.0));
  const ErrorStats s = compute_error_stats(rs);
  EXPECT_EQ(s.count, 5u);
  EXPECT_DOUBLE_EQ(s.room_accuracy, 0.8);
  EXPECT_DOUBLE_EQ(s.mae_m, 2.0);
  EXPECT_DOUBLE_EQ(s.variance_m2, 2.0);
  EXPECT_DOUBLE_EQ(s.std_m, std::sqrt(2.0));
  EXPECT_DOUBLE_EQ(s.mse_m2, 6.0);
  EXPECT_DOUBLE_EQ(s.rmse_m, std::sqrt(6.0));
  EXPECT_DOUBLE_EQ(s.median_m, 2.0);
  EXPECT_NEAR(s.p95_m, 3.8, 1e-12);
  EXPECT_DOUBLE_EQ(s.max_m, 4.0);
  EXPECT_DOUBLE_EQ(s.within_0_5m, 0.2);
  EXPECT_DOUBLE_EQ(s.within_1m, 0.4);
  EXPECT_DOUBLE_EQ(s.mean_ms, 3.0);
  EXPECT_DOUBLE_EQ(s.mean_network_ms, 2.0);
  EXPECT_DOUBLE_EQ(s.mean_search_ms, 1.0);
}

TEST(ErrorStats, EmptyIsAllZero) {
  const ErrorStats s = compute_error_stats({});
  EXPECT_EQ(s.count, 0u);
  EXPECT_EQ(s.mae_m, 0.0);
}

TEST(Percentile, InterpolatesLikeNumpy) {
  // numpy.percentile([1, 2, 3, 4], [0, 25, 50, 90, 100]) = [1, 1.75, 2.5, 3.7, 4]
  const std::vector<double> v = {4, 1, 3, 2};
  EXPECT_DOUBLE_EQ(percentile(v, 0), 1.0);
  EXPECT_DOUBLE_EQ(percentile(v, 25), 1.75);
  EXPECT_DOUBLE_EQ(percentile(v, 50), 2.5);
  EXPECT_NEAR(percentile(v, 90), 3.7, 1e-12);
  EXPECT_DOUBLE_EQ(percentile(v, 100), 4.0);
  EXPECT_THROW(percentile(v, 101), std::invalid_argument);
}

TEST(BoxStats, TukeyWhiskersAndOutliers) {
  // Quartiles of 1..9 are 3 and 7 (IQR 4), so the fences are -3 and 13: 100 is the one outlier and the upper
  // whisker stops at the largest value inside, 9.
  std::vector<double> v = {1, 2, 3, 4, 5, 6, 7, 8, 9};
  BoxStats b = box_stats(v);
  EXPECT_DOUBLE_EQ(b.q1, 3.0);
  EXPECT_DOUBLE_EQ(b.median, 5.0);
  EXPECT_DOUBLE_EQ(b.q3, 7.0);
  EXPECT_DOUBLE_EQ(b.whisker_low, 1.0);
  EXPECT_DOUBLE_EQ(b.whisker_high, 9.0);
  EXPECT_TRUE(b.outliers.empty());
  v.push_back(100);
  b = box_stats(v);
  ASSERT_EQ(b.outliers.size(), 1u);
  EXPECT_DOUBLE_EQ(b.outliers[0], 100.0);
  EXPECT_DOUBLE_EQ(b.whisker_high, 9.0);
}

TEST(Report, RendersEverySectionWithoutImages) {
  EvaluationResult ev;
  ev.conditions = {"TestCloudy", "TestSunny"};
  ev.room_names = {"A", "B"};
  for (int i = 0; i < 6; ++i) {
    QueryRecord r = record(0.1 * i, i % 3 != 0);
    r.condition = i < 3 ? "TestCloudy" : "TestSunny";
    r.image = "/nonexistent/q" + std::to_string(i) + ".jpeg";
    r.map_image = "/nonexistent/m.jpeg";
    ev.records.push_back(r);
  }
  std::vector<QueryRecord> c(ev.records.begin(), ev.records.begin() + 3), s(ev.records.begin() + 3, ev.records.end());
  ev.stats["TestCloudy"] = compute_error_stats(c);
  ev.stats["TestSunny"] = compute_error_stats(s);
  ev.stats["all"] = compute_error_stats(ev.records);
  ReportInputs in;
  in.evaluation = &ev;
  EpochRecord e;
  e.epoch = 1;
  e.train_loss = 1.0;
  e.val_accuracy = 0.5;
  in.training_history = {e};
  const std::string html = render_report_html(in);
  for (const char* part : {"<svg", "Room confusion matrix", "Floor plan", "Training", "Worst queries",
                           "image not found: /nonexistent/q", "TestSunny", "</html>"})
    EXPECT_NE(html.find(part), std::string::npos) << part;
}

}  // namespace
}  // namespace omniloc
