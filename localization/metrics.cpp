#include "localization/metrics.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace omniloc {

double percentile(std::vector<double> values, double q) {
  if (values.empty()) return 0.0;
  if (q < 0 || q > 100) throw std::invalid_argument("percentile: q must be in [0, 100]");
  std::sort(values.begin(), values.end());
  const double pos = q / 100.0 * static_cast<double>(values.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(pos));
  const size_t hi = std::min(lo + 1, values.size() - 1);
  const double frac = pos - static_cast<double>(lo);
  return values[lo] + (values[hi] - values[lo]) * frac;
}

ErrorStats compute_error_stats(const std::vector<QueryRecord>& records) {
  ErrorStats s;
  s.count = records.size();
  if (records.empty()) return s;
  std::vector<double> errors;
  errors.reserve(records.size());
  size_t correct = 0, within_half = 0, within_one = 0;
  double sum = 0, sum_sq = 0, ms = 0, net_ms = 0, search_ms = 0;
  for (const auto& r : records) {
    errors.push_back(r.error_m);
    sum += r.error_m;
    sum_sq += r.error_m * r.error_m;
    correct += r.true_room == r.pred_room;
    within_half += r.error_m <= 0.5;
    within_one += r.error_m <= 1.0;
    ms += r.network_ms + r.search_ms;
    net_ms += r.network_ms;
    search_ms += r.search_ms;
  }
  const double n = static_cast<double>(records.size());
  s.room_accuracy = correct / n;
  s.mae_m = sum / n;
  s.mse_m2 = sum_sq / n;
  s.rmse_m = std::sqrt(s.mse_m2);
  double var = 0;
  for (double e : errors) var += (e - s.mae_m) * (e - s.mae_m);
  s.variance_m2 = var / n;
  s.std_m = std::sqrt(s.variance_m2);
  s.median_m = percentile(errors, 50);
  s.p95_m = percentile(errors, 95);
  s.max_m = *std::max_element(errors.begin(), errors.end());
  s.within_0_5m = within_half / n;
  s.within_1m = within_one / n;
  s.mean_ms = ms / n;
  s.mean_network_ms = net_ms / n;
  s.mean_search_ms = search_ms / n;
  return s;
}

}  // namespace omniloc
