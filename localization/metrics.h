// Error statistics of the fine localization step, as the paper reports them per lighting condition, plus the
// retrieval conventions of the VPR literature (share of queries within 0.5 m and 1 m).
#pragma once

#include <string>
#include <vector>

namespace omniloc {

// One evaluated query: the row of errors.csv.
struct QueryRecord {
  std::string condition;  // "TestCloudy", ...
  std::string image;      // path of the query image
  std::string true_room, pred_room;
  double true_x = 0, true_y = 0, est_x = 0, est_y = 0;
  double error_m = 0;         // Euclidean x,y distance between true and retrieved position
  double probability = 0;     // softmax score of the predicted room
  std::string map_image;      // the retrieved map image
  double network_ms = 0, search_ms = 0;
};

struct ErrorStats {
  size_t count = 0;
  double room_accuracy = 0;  // share of queries whose predicted room is the true room, 0..1
  double mae_m = 0, variance_m2 = 0, std_m = 0, mse_m2 = 0, rmse_m = 0;
  double median_m = 0, p95_m = 0, max_m = 0;
  double within_0_5m = 0, within_1m = 0;  // shares, 0..1
  double mean_ms = 0, mean_network_ms = 0, mean_search_ms = 0;
};

// Variance is the population variance of the errors (numpy.var, as the authors' code); percentiles use linear
// interpolation between order statistics (numpy's default).
ErrorStats compute_error_stats(const std::vector<QueryRecord>& records);
double percentile(std::vector<double> values, double q);  // q in [0, 100]

}  // namespace omniloc
