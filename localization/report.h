// The evaluation report: one self-contained HTML file (inline SVG, images embedded as data URIs) with the
// paper's box plots of the error per condition, the room confusion matrix, a floor-plan plot of true and
// estimated positions, the training curves and the worst queries beside their retrieved map images.
#pragma once

#include <string>
#include <vector>

#include "localization/evaluate.h"
#include "localization/trainer.h"
#include "localization/visual_map.h"

namespace omniloc {

struct ReportInputs {
  std::string title = "omniloc evaluation";
  std::string model_description;              // e.g. "mobilenet_v3_large, 9 rooms, 3x128x512"
  const EvaluationResult* evaluation = nullptr;
  const VisualMap* map = nullptr;             // for the floor plan's map points (optional)
  std::vector<EpochRecord> training_history;  // optional
  int worst_queries_per_condition = 6;
};

std::string render_report_html(const ReportInputs& inputs);
void write_report(const std::string& path, const ReportInputs& inputs);

// Reads a training log (one JSON object per line, as `omniloc train` writes next to the model).
std::vector<EpochRecord> read_training_log(const std::string& path);

// Box-plot statistics (Tukey: whiskers at the last points within 1.5 IQR), exposed for tests.
struct BoxStats {
  double q1 = 0, median = 0, q3 = 0, whisker_low = 0, whisker_high = 0;
  std::vector<double> outliers;
};
BoxStats box_stats(const std::vector<double>& values);

}  // namespace omniloc
