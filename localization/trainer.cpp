#include "localization/trainer.h"

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numeric>
#include <stdexcept>

#include "engine/autograd.h"
#include "engine/ops.h"
#include "engine/optim.h"
#include "engine/random.h"
#include "engine/safetensors.h"
#include "layers/batch_norm.h"

namespace omniloc {

namespace {

std::atomic<bool> g_stop{false};

double now_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Streams derived from (seed, epoch, purpose) so that any epoch can be replayed on its own.
uint64_t derive_seed(uint64_t seed, int epoch, uint64_t purpose) {
  uint64_t x = seed ^ (0x9e3779b97f4a7c15ULL * static_cast<uint64_t>(epoch + 1)) ^ (purpose << 56);
  x ^= x >> 33;
  x *= 0xff51afd7ed558ccdULL;
  x ^= x >> 33;
  return x;
}

std::vector<size_t> shuffled_order(size_t n, uint64_t seed) {
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  Rng rng(seed);
  for (size_t i = n; i > 1; --i) std::swap(order[i - 1], order[static_cast<size_t>(rng.uniform_int(i))]);
  return order;
}

std::vector<size_t> identity_order(size_t n) {
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  return order;
}

std::vector<BatchNorm2d*> batch_norms(Backbone& net) {
  std::vector<BatchNorm2d*> out;
  for (auto& [name, m] : net.named_modules())
    if (auto* bn = dynamic_cast<BatchNorm2d*>(m)) out.push_back(bn);
  return out;
}

// ---- checkpoints: the model, the best model so far, the optimiser state and the history, in one file ------

nlohmann::json history_to_json(const std::vector<EpochRecord>& history) {
  nlohmann::json h = nlohmann::json::array();
  for (const auto& e : history)
    h.push_back({{"epoch", e.epoch},
                 {"train_loss", e.train_loss},
                 {"train_accuracy", e.train_accuracy},
                 {"val_loss", e.val_loss},
                 {"val_accuracy", e.val_accuracy},
                 {"seconds", e.seconds},
                 {"images_per_second", e.images_per_second},
                 {"best", e.best}});
  return h;
}

std::vector<EpochRecord> history_from_json(const nlohmann::json& h) {
  std::vector<EpochRecord> out;
  for (const auto& j : h) {
    EpochRecord e;
    e.epoch = j.at("epoch").get<int>();
    e.train_loss = j.at("train_loss").get<double>();
    e.train_accuracy = j.at("train_accuracy").get<double>();
    e.val_loss = j.at("val_loss").get<double>();
    e.val_accuracy = j.at("val_accuracy").get<double>();
    e.seconds = j.at("seconds").get<double>();
    e.images_per_second = j.at("images_per_second").get<double>();
    e.best = j.at("best").get<bool>();
    out.push_back(e);
  }
  return out;
}

struct CheckpointState {
  int epochs_done = 0;
  std::vector<EpochRecord> history;
  double best_val_accuracy = -1;
  int best_epoch = 0;
};

void save_checkpoint(const std::string& path, Backbone& net, const std::map<std::string, Tensor>& best_state,
                     Sgd& optimizer, const CheckpointState& state) {
  SafetensorsFile f;
  for (auto& [name, t] : net.named_tensors()) f.tensors.emplace_back("model." + name, RawTensor::from_tensor(*t));
  for (auto& [name, t] : best_state) f.tensors.emplace_back("best." + name, RawTensor::from_tensor(t));
  const auto params = net.named_parameters();
  auto& buffers = optimizer.momentum_buffers();
  for (size_t i = 0; i < buffers.size() && i < params.size(); ++i)
    if (buffers[i].defined()) f.tensors.emplace_back("momentum." + params[i].first, RawTensor::from_tensor(buffers[i]));
  f.metadata["omniloc.checkpoint"] = "1";
  f.metadata["omniloc.arch"] = net.arch();
  f.metadata["epochs_done"] = std::to_string(state.epochs_done);
  f.metadata["sgd_steps"] = std::to_string(optimizer.step_count());
  f.metadata["best_val_accuracy"] = nlohmann::json(state.best_val_accuracy).dump();
  f.metadata["best_epoch"] = std::to_string(state.best_epoch);
  f.metadata["history"] = history_to_json(state.history).dump();
  write_safetensors(path, f);  // atomic: temporary file, then rename
}

CheckpointState load_checkpoint(const std::string& path, Backbone& net, std::map<std::string, Tensor>& best_state,
                                Sgd& optimizer) {
  const SafetensorsFile f = read_safetensors(path);
  auto meta = [&](const char* key) {
    auto it = f.metadata.find(key);
    if (it == f.metadata.end()) throw std::runtime_error("checkpoint " + path + ": missing metadata " + key);
    return it->second;
  };
  if (meta("omniloc.checkpoint") != "1") throw std::runtime_error("checkpoint " + path + ": unknown version");
  if (meta("omniloc.arch") != net.arch())
    throw std::runtime_error("checkpoint " + path + " is for " + meta("omniloc.arch") + ", not " + net.arch());
  std::map<std::string, Tensor> model_state;
  best_state.clear();
  std::map<std::string, Tensor> momentum;
  for (const auto& [name, raw] : f.tensors) {
    if (name.rfind("model.", 0) == 0) model_state[name.substr(6)] = raw.to_float_tensor();
    else if (name.rfind("best.", 0) == 0) best_state[name.substr(5)] = raw.to_float_tensor();
    else if (name.rfind("momentum.", 0) == 0) momentum[name.substr(9)] = raw.to_float_tensor();
  }
  net.load_state_dict(model_state, true);
  const auto params = net.named_parameters();
  auto& buffers = optimizer.momentum_buffers();
  buffers.resize(params.size());
  for (size_t i = 0; i < params.size(); ++i) {
    auto it = momentum.find(params[i].first);
    buffers[i] = it == momentum.end() ? Tensor() : it->second;
  }
  optimizer.set_step_count(std::stoll(meta("sgd_steps")));
  CheckpointState s;
  s.epochs_done = std::stoi(meta("epochs_done"));
  s.best_val_accuracy = nlohmann::json::parse(meta("best_val_accuracy")).get<double>();
  s.best_epoch = std::stoi(meta("best_epoch"));
  s.history = history_from_json(nlohmann::json::parse(meta("history")));
  return s;
}

std::map<std::string, Tensor> snapshot(Backbone& net) {
  std::map<std::string, Tensor> out;
  for (auto& [name, t] : net.named_tensors()) out[name] = t->clone();
  return out;
}

}  // namespace

void request_training_stop() { g_stop = true; }
bool training_stop_requested() { return g_stop.load(); }

void recalibrate_batch_norm(Backbone& net, BatchLoader& loader, int batch_size) {
  auto bns = batch_norms(net);
  if (bns.empty()) return;
  std::vector<float> saved_momentum;
  for (BatchNorm2d* bn : bns) {
    saved_momentum.push_back(bn->config().momentum);
    bn->running_mean.fill_(0.0f);
    bn->running_var.fill_(1.0f);
  }
  const bool was_training = net.is_training();
  net.train(true);
  NoGradGuard no_grad;
  loader.start_epoch(identity_order(loader.size()), batch_size);
  Batch batch;
  int k = 0;
  while (loader.next(batch)) {
    // A cumulative average: the k-th batch gets weight 1/(k+1), as PyTorch's momentum=None.
    for (BatchNorm2d* bn : bns) bn->set_momentum(1.0f / static_cast<float>(k + 1));
    net.forward(batch.images);
    ++k;
  }
  for (size_t i = 0; i < bns.size(); ++i) bns[i]->set_momentum(saved_momentum[i]);
  net.train(was_training);
}

EvalScore evaluate_classifier(Backbone& net, BatchLoader& loader, int batch_size,
                              const std::function<void(size_t, size_t)>& on_batch) {
  const bool was_training = net.is_training();
  net.eval();
  NoGradGuard no_grad;
  loader.start_epoch(identity_order(loader.size()), batch_size);
  Batch batch;
  size_t correct = 0, seen = 0, done = 0;
  double loss_sum = 0;
  const size_t batches = (loader.size() + batch_size - 1) / batch_size;
  while (loader.next(batch)) {
    const BackboneOutput out = net.forward(batch.images);
    const Tensor loss = ops::cross_entropy(out.logits, batch.labels);
    const int64_t n = out.logits.size(0), c = out.logits.size(1);
    const float* l = out.logits.data();
    for (int64_t i = 0; i < n; ++i) {
      const int64_t pred = std::max_element(l + i * c, l + (i + 1) * c) - (l + i * c);
      correct += pred == batch.labels[i];
    }
    loss_sum += loss.item() * n;
    seen += n;
    if (on_batch) on_batch(++done, batches);
  }
  net.train(was_training);
  EvalScore s;
  if (seen) {
    s.accuracy = static_cast<double>(correct) / seen;
    s.loss = loss_sum / seen;
  }
  return s;
}

TrainResult train_classifier(Backbone& net, const std::vector<LabeledImage>& train_set,
                             const std::vector<LabeledImage>& val_set, const TrainOptions& options,
                             const std::function<void(const TrainProgress&)>& on_progress,
                             const std::function<void(const EpochRecord&)>& on_epoch) {
  if (train_set.empty()) throw std::invalid_argument("training set is empty");
  if (val_set.empty()) throw std::invalid_argument("validation set is empty");
  if (options.batch_size < 1) throw std::invalid_argument("batch size must be at least 1");
  for (const auto& s : train_set)
    if (s.label < 0 || s.label >= net.num_classes())
      throw std::invalid_argument("label " + std::to_string(s.label) + " of " + s.path + " is outside the model's " +
                                  std::to_string(net.num_classes()) + " classes");

  BatchLoader train_loader(train_set, options.loader);
  BatchLoader val_loader(val_set, options.loader);

  SgdOptions sgd;
  sgd.lr = options.lr;
  sgd.momentum = options.momentum;
  sgd.weight_decay = options.weight_decay;
  Sgd optimizer(net.parameters(), sgd);

  TrainResult result;
  CheckpointState state;
  std::map<std::string, Tensor> best_state;
  if (options.resume && !options.checkpoint_path.empty() && std::filesystem::exists(options.checkpoint_path)) {
    state = load_checkpoint(options.checkpoint_path, net, best_state, optimizer);
  }
  result.history = state.history;
  result.best_val_accuracy = state.best_val_accuracy;
  result.best_epoch = state.best_epoch;

  std::ofstream log;
  if (!options.log_path.empty()) {
    log.open(options.log_path, state.epochs_done > 0 ? std::ios::app : std::ios::trunc);
    if (!log) throw std::runtime_error("cannot write the training log " + options.log_path);
  }

  const bool already_perfect = options.stop_at_full_accuracy && state.best_val_accuracy >= 1.0;
  int epochs_this_run = 0;
  bool stopped = false;
  for (int epoch = state.epochs_done + 1; epoch <= options.epochs && !already_perfect; ++epoch) {
    if (options.max_epochs_this_run >= 0 && epochs_this_run >= options.max_epochs_this_run) {
      stopped = true;
      break;
    }
    const double t0 = now_seconds();
    net.train(true);
    net.set_random_seed(derive_seed(options.seed, epoch, 1));
    train_loader.start_epoch(shuffled_order(train_set.size(), derive_seed(options.seed, epoch, 0)),
                             options.batch_size);
    TrainProgress progress;
    progress.epoch = epoch;
    progress.epochs = options.epochs;
    progress.batches = (train_set.size() + options.batch_size - 1) / options.batch_size;
    progress.phase = "train";
    double loss_sum = 0;
    size_t correct = 0, seen = 0;
    Batch batch;
    while (train_loader.next(batch)) {
      if (training_stop_requested()) {
        stopped = true;
        break;
      }
      optimizer.zero_grad();
      const BackboneOutput out = net.forward(batch.images);
      Tensor loss = ops::cross_entropy(out.logits, batch.labels);
      const int64_t n = out.logits.size(0), c = out.logits.size(1);
      const float* l = out.logits.data();
      for (int64_t i = 0; i < n; ++i) {
        const int64_t pred = std::max_element(l + i * c, l + (i + 1) * c) - (l + i * c);
        correct += pred == batch.labels[i];
      }
      const float loss_value = loss.item();
      if (!std::isfinite(loss_value))
        throw std::runtime_error("training diverged: the loss of epoch " + std::to_string(epoch) + " batch " +
                                 std::to_string(progress.batch + 1) + " is " + std::to_string(loss_value) +
                                 " (try a lower --lr)");
      loss.backward();
      optimizer.step();
      loss_sum += static_cast<double>(loss_value) * n;
      seen += n;
      ++progress.batch;
      if (on_progress) {
        const double elapsed = now_seconds() - t0;
        progress.loss = loss_sum / seen;
        progress.accuracy = static_cast<double>(correct) / seen;
        progress.images_per_second = seen / std::max(elapsed, 1e-9);
        const double per_batch = elapsed / progress.batch;
        progress.eta_seconds = per_batch * ((progress.batches - progress.batch) +
                                            static_cast<double>(progress.batches) * (options.epochs - epoch));
        on_progress(progress);
      }
    }
    if (stopped) break;

    if (options.bn_recalibrate) {
      progress.phase = "recalibrate";
      if (on_progress) on_progress(progress);
      recalibrate_batch_norm(net, train_loader, options.batch_size);
    }
    progress.phase = "validate";
    if (on_progress) on_progress(progress);
    const EvalScore val = evaluate_classifier(net, val_loader, options.batch_size);

    EpochRecord rec;
    rec.epoch = epoch;
    rec.train_loss = loss_sum / std::max<size_t>(seen, 1);
    rec.train_accuracy = static_cast<double>(correct) / std::max<size_t>(seen, 1);
    rec.val_loss = val.loss;
    rec.val_accuracy = val.accuracy;
    rec.seconds = now_seconds() - t0;
    rec.images_per_second = seen / std::max(rec.seconds, 1e-9);
    rec.best = val.accuracy > result.best_val_accuracy;
    if (rec.best) {
      result.best_val_accuracy = val.accuracy;
      result.best_epoch = epoch;
      best_state = snapshot(net);
    }
    result.history.push_back(rec);
    if (log) {
      nlohmann::json j = history_to_json({rec})[0];
      log << j.dump() << "\n" << std::flush;
    }
    if (on_epoch) on_epoch(rec);
    ++epochs_this_run;
    state.epochs_done = epoch;
    state.history = result.history;
    state.best_val_accuracy = result.best_val_accuracy;
    state.best_epoch = result.best_epoch;
    if (!options.checkpoint_path.empty()) save_checkpoint(options.checkpoint_path, net, best_state, optimizer, state);
    if (options.stop_at_full_accuracy && val.accuracy >= 1.0) break;
  }
  result.finished = !stopped;
  if (!best_state.empty()) net.load_state_dict(best_state, true);
  net.eval();
  return result;
}

}  // namespace omniloc
