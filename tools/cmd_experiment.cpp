// `omniloc experiment`: the paper's grid of backbones x training sets x conditions, resumable.
#include <csignal>
#include <cstdio>

#include "localization/experiment.h"
#include "tools/cli.h"
#include "tools/progress.h"

namespace {

using namespace omniloc;

const char* kUsage = R"(usage: omniloc experiment --config FILE.json --out DIR [--threads T]

Trains and evaluates every backbone x training set of the config one after another (localization/experiment.h
documents the config). Runs already evaluated are skipped and an interrupted training resumes from its
checkpoint, so the command can be stopped and rerun. Writes DIR/tables.md and tables.csv (the paper's tables:
room accuracy and MAE by backbone and condition, and by augmentation set), DIR/summary.json and DIR/report.html,
and each run's model, map and evaluation under DIR/<arch>/<training set>/.)";

void on_signal(int) { request_training_stop(); }

int run_experiment_cmd(const std::vector<std::string>& args) {
  cli::ArgParser a(args, {"config", "out", "threads"});
  if (!a.positionals().empty()) throw cli::UsageError("unexpected argument '" + a.positionals()[0] + "'");
  cli::apply_threads(a);
  const ExperimentConfig config = load_experiment_config(a.required("config"));
  const std::string out = a.required("out");
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  cli::ProgressLine line;
  ExperimentEvents ev;
  ev.message = [&](const std::string& s) { line.update(s, true); };
  ev.train_progress = [&](const TrainProgress& p) {
    line.update("  epoch " + std::to_string(p.epoch) + "/" + std::to_string(p.epochs) + " " +
                cli::progress_bar(static_cast<double>(p.batch) / std::max<size_t>(p.batches, 1)) + " " + p.phase);
  };
  ev.epoch_done = [&](const EpochRecord& e) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "  epoch %d: loss %.4f, train acc %.3f, val acc %.3f%s", e.epoch, e.train_loss,
                  e.train_accuracy, e.val_accuracy, e.best ? " (best)" : "");
    line.update(buf, true);
  };
  const auto runs = run_experiment(config, out, ev);
  line.finish();
  std::printf("%s\n", experiment_tables_markdown(config, runs).c_str());
  std::printf("tables in %s/tables.md, report in %s/report.html\n", out.c_str(), out.c_str());
  return 0;
}

const cli::Command kExperiment{{"experiment", "run a grid of backbones x training sets x conditions (resumable)",
                                kUsage, run_experiment_cmd}};

}  // namespace
