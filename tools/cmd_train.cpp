// `omniloc train`: fine-tune (or train from scratch) a backbone to classify the rooms.
#include <csignal>
#include <cstdio>

#include "engine/threading.h"
#include "localization/pipeline.h"
#include "tools/cli.h"
#include "tools/progress.h"

namespace {

using namespace omniloc;

const char* kUsage = R"(usage: omniloc train --data ROOT (--init MODEL.safetensors | --scratch --arch A) --out MODEL.safetensors
                     [--arch A] [--train-set TrainingBaseline | TrainingDA/DA4 | FILE.csv] [--val-set Validation]
                     [--epochs 30] [--batch 16] [--lr 1e-3] [--momentum 0.9] [--weight-decay 0] [--seed 0]
                     [--threads T] [--height 128 --width 512] [--no-bn-recalibrate] [--resume]
                     [--loader-threads 2]

The paper's fine-tuning: cross-entropy, SGD with momentum, shuffled batches, validation after every epoch in
eval mode, the best validation accuracy kept, stop at 100 %. Writes MODEL.safetensors (the best epoch, with the
room names in its metadata), MODEL.ckpt.safetensors (a checkpoint after every epoch; --resume continues from
it with the same result as an uninterrupted run) and MODEL.train.jsonl (one line per epoch).
BatchNorm running statistics are recomputed over the training set before each validation unless
--no-bn-recalibrate (docs/training.md says why).)";

void on_signal(int) { request_training_stop(); }

int run_train(const std::vector<std::string>& args) {
  cli::ArgParser a(args,
                   {"data", "init", "arch", "out", "train-set", "val-set", "epochs", "batch", "lr", "momentum",
                    "weight-decay", "seed", "threads", "height", "width", "loader-threads"},
                   {"scratch", "no-bn-recalibrate", "resume"});
  if (!a.positionals().empty()) throw cli::UsageError("unexpected argument '" + a.positionals()[0] + "'");
  cli::apply_threads(a);
  TrainJob job;
  job.data_root = a.get("data", "");
  job.out_model = a.required("out");
  job.arch = a.get("arch", "");
  job.init_model = a.get("init", "");
  job.scratch = a.flag("scratch");
  if (job.scratch == !job.init_model.empty()) throw cli::UsageError("give exactly one of --init MODEL and --scratch");
  if (job.data_root.empty() && (!a.has("train-set") || !a.has("val-set")))
    throw cli::UsageError("give --data ROOT (or both --train-set and --val-set)");
  job.train_set = a.get("train-set", "TrainingBaseline");
  job.val_set = a.get("val-set", "Validation");
  job.input_height = a.get_int("height", 128);
  job.input_width = a.get_int("width", 512);
  TrainOptions& o = job.options;
  o.epochs = a.get_int("epochs", 30);
  o.batch_size = a.get_int("batch", 16);
  o.lr = static_cast<float>(a.get_double("lr", 1e-3));
  o.momentum = static_cast<float>(a.get_double("momentum", 0.9));
  o.weight_decay = static_cast<float>(a.get_double("weight-decay", 0.0));
  o.seed = static_cast<uint64_t>(a.get_int64("seed", 0));
  o.bn_recalibrate = !a.flag("no-bn-recalibrate");
  o.resume = a.flag("resume");
  o.loader.threads = a.get_int("loader-threads", 2);
  if (o.epochs < 1 || o.batch_size < 1 || o.lr <= 0 || job.input_height < 1 || job.input_width < 1)
    throw cli::UsageError("--epochs, --batch, --lr, --height and --width must be positive");

  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  cli::ProgressLine line;
  std::fprintf(stderr, "training %s on %s (%d threads)\n", job.scratch ? job.arch.c_str() : job.init_model.c_str(),
               resolve_split(job.data_root, job.train_set).c_str(), num_threads());
  auto progress = [&](const TrainProgress& p) {
    char buf[256];
    if (p.phase == "train")
      std::snprintf(buf, sizeof buf, "epoch %d/%d %s batch %zu/%zu  %.1f img/s  loss %.4f  acc %.3f  ETA %s", p.epoch,
                    p.epochs, cli::progress_bar(static_cast<double>(p.batch) / std::max<size_t>(p.batches, 1)).c_str(),
                    p.batch, p.batches, p.images_per_second, p.loss, p.accuracy,
                    cli::format_duration(p.eta_seconds).c_str());
    else
      std::snprintf(buf, sizeof buf, "epoch %d/%d  %s...", p.epoch, p.epochs, p.phase.c_str());
    line.update(buf);
  };
  auto epoch_done = [&](const EpochRecord& e) {
    char buf[256];
    std::snprintf(buf, sizeof buf,
                  "epoch %d: train loss %.4f acc %.3f | val loss %.4f acc %.3f%s | %.1f s, %.1f img/s", e.epoch,
                  e.train_loss, e.train_accuracy, e.val_loss, e.val_accuracy, e.best ? " (best)" : "", e.seconds,
                  e.images_per_second);
    line.update(buf, true);
  };
  const TrainJobResult r = run_training(job, progress, epoch_done);
  line.finish();
  if (!r.result.finished) {
    std::fprintf(stderr, "stopped; the checkpoint %s holds the last finished epoch: rerun with --resume\n",
                 checkpoint_path_for(job.out_model).c_str());
    return 130;
  }
  std::printf("best validation accuracy %.4f at epoch %d; model written to %s\n", r.result.best_val_accuracy,
              r.result.best_epoch, job.out_model.c_str());
  return 0;
}

const cli::Command kTrain{{"train", "fine-tune a backbone to classify the rooms (the paper's training)", kUsage,
                           run_train}};

}  // namespace
