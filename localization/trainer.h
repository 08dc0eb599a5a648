// The paper's fine-tuning: cross-entropy, SGD with momentum, shuffled batches, validation after every epoch in
// eval mode (then back to train mode), the best validation accuracy kept, stop at 100 %.
//
// Deterministic for a seed and thread count: the shuffle of epoch e and the dropout stream of epoch e are both
// derived from (seed, e), so a run resumed from the checkpoint of epoch e-1 continues exactly as an
// uninterrupted one.
//
// BatchNorm recalibration (on by default, docs/training.md): before each validation, the running statistics are
// recomputed over the training set as a cumulative average of batch statistics (PyTorch's momentum=None), in
// train mode with no gradient. With MobileNetV3's BN momentum of 0.01 the running statistics otherwise lag far
// behind the weights when training from scratch, and eval-mode accuracy stays near chance.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "localization/batch_loader.h"
#include "models/backbone.h"

namespace omniloc {

struct TrainOptions {
  int epochs = 30;
  int batch_size = 16;
  float lr = 1e-3f;
  float momentum = 0.9f;
  float weight_decay = 0.0f;
  uint64_t seed = 0;
  bool bn_recalibrate = true;
  bool stop_at_full_accuracy = true;
  LoaderOptions loader;
  std::string checkpoint_path;  // written atomically after every epoch; empty: no checkpoints
  bool resume = false;          // continue from checkpoint_path if it exists
  std::string log_path;         // one JSON line per epoch; empty: none
  int max_epochs_this_run = -1;  // stop (as if interrupted) after this many epochs; for tests of --resume
};

struct EpochRecord {
  int epoch = 0;  // 1-based
  double train_loss = 0, train_accuracy = 0;
  double val_loss = 0, val_accuracy = 0;
  double seconds = 0, images_per_second = 0;
  bool best = false;
};

struct TrainProgress {
  int epoch = 0, epochs = 0;
  size_t batch = 0, batches = 0;
  double loss = 0, accuracy = 0;  // running averages over the epoch so far
  double images_per_second = 0, eta_seconds = 0;
  std::string phase;  // "train", "recalibrate", "validate"
};

struct TrainResult {
  std::vector<EpochRecord> history;
  double best_val_accuracy = -1;
  int best_epoch = 0;
  bool finished = false;  // false when stopped early by max_epochs_this_run or an interrupt
};

// Trains `net` in place; on return it holds the weights of the best validation epoch.
TrainResult train_classifier(Backbone& net, const std::vector<LabeledImage>& train_set,
                             const std::vector<LabeledImage>& val_set, const TrainOptions& options,
                             const std::function<void(const TrainProgress&)>& on_progress = {},
                             const std::function<void(const EpochRecord&)>& on_epoch = {});

// Recomputes every BatchNorm's running statistics over `loader`'s samples (cumulative average), no gradient.
void recalibrate_batch_norm(Backbone& net, BatchLoader& loader, int batch_size);

// Top-1 accuracy and mean cross-entropy in eval mode, no gradient.
struct EvalScore {
  double accuracy = 0, loss = 0;
};
EvalScore evaluate_classifier(Backbone& net, BatchLoader& loader, int batch_size,
                              const std::function<void(size_t, size_t)>& on_batch = {});

// Set by SIGINT/SIGTERM handlers (installed by the CLI): training stops after the current batch, keeping the
// last epoch's checkpoint.
void request_training_stop();
bool training_stop_requested();

}  // namespace omniloc
