// `omniloc eval`: the paper's results per lighting condition, and the HTML report.
#include <cstdio>
#include <sstream>

#include "localization/pipeline.h"
#include "tools/cli.h"
#include "tools/progress.h"

namespace {

using namespace omniloc;

const char* kUsage = R"(usage: omniloc eval --model MODEL.safetensors --map MAP.safetensors --data ROOT --out DIR
                    [--conditions TestCloudy,TestNight,TestSunny] [--global] [--no-html] [--train-log FILE]
                    [--threads T] [--precision fp32|bf16] [--winograd on|lean|off] [--int8-linear]

Localizes every image of each test condition (batch 1, as the paper times it) and reports, per condition and
over all: room accuracy; MAE, variance, std, MSE, RMSE, median and 95th percentile of the error in metres; the
share of queries within 0.5 m and 1 m; the mean time per query. Writes DIR/results.json, DIR/results.csv,
DIR/errors.csv (every query: the box plots' data) and DIR/report.html (one self-contained file).
--precision bf16 runs the network's GEMM convolutions in bfloat16 with FP32 accumulation (AVX512_BF16).
--winograd lean / off and --int8-linear: as for omniloc infer (less memory for Winograd's weights; the linear
layers in INT8: weights and inputs quantised, int32 dot products).)";

std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

int run_eval(const std::vector<std::string>& args) {
  cli::ArgParser a(args, {"model", "map", "data", "out", "conditions", "threads", "train-log", "precision", "winograd"}, {"global", "no-html", "int8-linear"});
  if (!a.positionals().empty()) throw cli::UsageError("unexpected argument '" + a.positionals()[0] + "'");
  cli::apply_threads(a);
  cli::apply_precision(a);
  cli::apply_winograd(a);
  cli::apply_int8_linear(a);
  EvalJob job;
  job.model_path = a.required("model");
  job.map_path = a.required("map");
  job.data_root = a.required("data");
  job.out_dir = a.required("out");
  if (a.has("conditions")) job.conditions = split_commas(a.get("conditions", ""));
  if (job.conditions.empty()) throw cli::UsageError("--conditions is empty");
  job.global_search = a.flag("global");
  job.write_html = !a.flag("no-html");
  job.training_log = a.get("train-log", "");
  cli::ProgressLine line;
  const EvaluationResult r = run_evaluation(job, [&](size_t done, size_t total) {
    line.update("localizing " + std::to_string(done) + "/" + std::to_string(total) + " " +
                    cli::progress_bar(static_cast<double>(done) / std::max<size_t>(total, 1)),
                done == total);
  });
  std::printf("%s", format_results_table(r).c_str());
  std::printf("results in %s/results.json, errors.csv%s\n", job.out_dir.c_str(),
              job.write_html ? ", report.html" : "");
  return 0;
}

const cli::Command kEval{{"eval", "evaluate localization per lighting condition and write the report", kUsage,
                          run_eval}};

}  // namespace
