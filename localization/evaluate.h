// `omniloc eval`: every query of each test condition through the localizer, then the paper's statistics per
// condition and over all of them, written as a table, CSV, JSON, errors.csv (the box plots' data) and the
// HTML report.
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "localization/dataset.h"
#include "localization/localizer.h"
#include "localization/metrics.h"

namespace omniloc {

struct ConditionSet {
  std::string name;  // "TestCloudy", ...
  Dataset data;
};

struct EvaluationResult {
  std::vector<std::string> conditions;                 // in order; "all" is not among them
  std::vector<QueryRecord> records;                    // every query
  std::map<std::string, ErrorStats> stats;             // per condition and "all"
  std::vector<std::string> room_names;
};

// Localizes every image (batch 1, as the paper times it) and gathers the statistics.
EvaluationResult evaluate_localization(Localizer& localizer, const std::vector<ConditionSet>& sets,
                                       const std::function<void(size_t done, size_t total)>& on_query = {});

// Writes DIR/results.json, DIR/results.csv, DIR/errors.csv. Returns the table as text (also for stdout).
std::string write_evaluation(const EvaluationResult& result, const std::string& dir);
std::string format_results_table(const EvaluationResult& result);

}  // namespace omniloc
