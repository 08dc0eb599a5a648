#include "localization/pipeline.h"

#include <filesystem>
#include <stdexcept>

#include "engine/autograd.h"
#include "localization/localizer.h"
#include "localization/report.h"

namespace omniloc {

namespace fs = std::filesystem;

std::string checkpoint_path_for(const std::string& model_path) {
  fs::path p(model_path);
  return (p.parent_path() / (p.stem().string() + ".ckpt.safetensors")).string();
}

std::string training_log_path_for(const std::string& model_path) {
  fs::path p(model_path);
  return (p.parent_path() / (p.stem().string() + ".train.jsonl")).string();
}

std::string resolve_split(const std::string& data_root, const std::string& split) {
  if (!data_root.empty()) {
    const fs::path joined = fs::path(data_root) / split;
    if (fs::exists(joined)) return joined.string();
  }
  if (fs::exists(split)) return split;
  throw DatasetError("dataset split '" + split + "' not found" +
                     (data_root.empty() ? std::string() : " under " + data_root));
}

std::vector<std::string> model_room_names(const ModelMetadata& meta) {
  if (!meta.class_names.empty()) return meta.class_names;
  std::vector<std::string> names;
  for (int i = 0; i < meta.num_classes; ++i) names.push_back("room" + std::to_string(i));
  return names;
}

namespace {
std::vector<LabeledImage> labeled(const Dataset& d) {
  std::vector<LabeledImage> out;
  out.reserve(d.samples.size());
  for (const auto& s : d.samples) out.push_back({s.path, s.room});
  return out;
}
}  // namespace

TrainJobResult run_training(const TrainJob& job, const std::function<void(const TrainProgress&)>& on_progress,
                            const std::function<void(const EpochRecord&)>& on_epoch) {
  if (job.out_model.empty()) throw std::invalid_argument("no output model path");
  const Dataset train = load_dataset(resolve_split(job.data_root, job.train_set));
  DatasetOptions against_train;
  against_train.room_names = &train.room_names;
  const Dataset val = load_dataset(resolve_split(job.data_root, job.val_set), against_train);
  if (train.samples.empty()) throw DatasetError("the training set " + job.train_set + " holds no images");

  TrainJobResult out;
  std::unique_ptr<Backbone> net;
  const int rooms = static_cast<int>(train.room_names.size());
  if (job.scratch) {
    if (job.arch.empty()) throw std::invalid_argument("--scratch needs --arch");
    net = create_backbone(job.arch, rooms);
    net->reset_parameters(job.options.seed);
    out.meta.arch = job.arch;
    out.meta.input_height = job.input_height;
    out.meta.input_width = job.input_width;
  } else {
    if (job.init_model.empty()) throw std::invalid_argument("give --init MODEL.safetensors or --scratch");
    LoadedModel init = load_model(job.init_model);
    if (!job.arch.empty() && job.arch != init.meta.arch)
      throw std::invalid_argument("--arch " + job.arch + " but " + job.init_model + " is a " + init.meta.arch);
    if (init.meta.num_classes != rooms)
      throw std::invalid_argument(job.init_model + " has " + std::to_string(init.meta.num_classes) +
                                  " classes but the training set has " + std::to_string(rooms) +
                                  " rooms: convert it with `omniloc convert --classes " + std::to_string(rooms) +
                                  "`");
    net = std::move(init.net);
    out.meta = init.meta;
  }
  out.meta.num_classes = rooms;
  out.meta.class_names = train.room_names;

  TrainOptions options = job.options;
  options.loader.height = out.meta.input_height;
  options.loader.width = out.meta.input_width;
  options.loader.normalization =
      out.meta.normalization == "imagenet" ? Normalization::ImageNet : Normalization::None;
  if (options.checkpoint_path.empty()) options.checkpoint_path = checkpoint_path_for(job.out_model);
  if (options.log_path.empty()) options.log_path = training_log_path_for(job.out_model);
  if (!fs::path(job.out_model).parent_path().empty()) fs::create_directories(fs::path(job.out_model).parent_path());

  out.result = train_classifier(*net, labeled(train), labeled(val), options, on_progress, on_epoch);
  out.meta.extra["omniloc.train_set"] = job.train_set;
  out.meta.extra["omniloc.best_val_accuracy"] = std::to_string(out.result.best_val_accuracy);
  out.meta.extra["omniloc.best_epoch"] = std::to_string(out.result.best_epoch);
  if (out.result.finished) save_model(job.out_model, *net, out.meta);
  return out;
}

VisualMap build_visual_map(Backbone& net, const ModelMetadata& meta, const Dataset& images, int batch,
                           const std::function<void(size_t, size_t)>& on_progress) {
  const std::vector<std::string> rooms = model_room_names(meta);
  std::vector<int> room_of(images.room_names.size(), -1);
  for (size_t i = 0; i < images.room_names.size(); ++i) {
    for (size_t j = 0; j < rooms.size(); ++j)
      if (rooms[j] == images.room_names[i]) room_of[i] = static_cast<int>(j);
    if (room_of[i] < 0)
      throw DatasetError("the map images hold room '" + images.room_names[i] +
                         "', which the model does not know (its rooms come from its training set)");
  }
  net.eval();
  VisualMap map(meta.arch, model_fingerprint(net), net.descriptor_size(), rooms);
  LoaderOptions lo;
  lo.height = meta.input_height;
  lo.width = meta.input_width;
  lo.normalization = meta.normalization == "imagenet" ? Normalization::ImageNet : Normalization::None;
  lo.cache_bytes = 0;  // every image is read once
  std::vector<LabeledImage> list;
  for (const auto& s : images.samples) list.push_back({s.path, s.room});
  BatchLoader loader(list, lo);
  std::vector<size_t> order(list.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  loader.start_epoch(order, batch);
  Batch b;
  size_t done = 0;
  while (loader.next(b)) {
    const BackboneOutput out = describe_batch(net, b.images);
    const int64_t d = out.descriptor.size(1);
    for (size_t i = 0; i < b.indices.size(); ++i) {
      const Sample& s = images.samples[b.indices[i]];
      map.add(MapEntry{s.path, room_of[s.room], static_cast<float>(s.x), static_cast<float>(s.y)},
              out.descriptor.data() + static_cast<int64_t>(i) * d);
    }
    done += b.indices.size();
    if (on_progress) on_progress(done, list.size());
  }
  return map;
}

EvaluationResult run_evaluation(const EvalJob& job, const std::function<void(size_t, size_t)>& on_query) {
  LoadedModel model = load_model(job.model_path);
  const std::string description = model.meta.arch + ", " + std::to_string(model.meta.num_classes) + " rooms, 3x" +
                                  std::to_string(model.meta.input_height) + "x" +
                                  std::to_string(model.meta.input_width) +
                                  (job.global_search ? ", global search" : ", search within the predicted room");
  const std::vector<std::string> rooms = model_room_names(model.meta);
  LocalizerOptions lo;
  lo.global_search = job.global_search;
  Localizer localizer(std::move(model), VisualMap::load(job.map_path), lo);
  std::vector<ConditionSet> sets;
  DatasetOptions dopt;
  dopt.room_names = &rooms;
  dopt.allow_empty_rooms = true;
  for (const auto& c : job.conditions) sets.push_back({c, load_dataset(resolve_split(job.data_root, c), dopt)});
  EvaluationResult result = evaluate_localization(localizer, sets, on_query);
  if (!job.out_dir.empty()) {
    write_evaluation(result, job.out_dir);
    if (job.write_html) {
      ReportInputs in;
      in.title = "omniloc: hierarchical localization report";
      in.model_description = description;
      in.evaluation = &result;
      in.map = &localizer.map();
      const std::string log = job.training_log.empty() ? training_log_path_for(job.model_path) : job.training_log;
      in.training_history = read_training_log(log);
      write_report((fs::path(job.out_dir) / "report.html").string(), in);
    }
  }
  return result;
}

}  // namespace omniloc
