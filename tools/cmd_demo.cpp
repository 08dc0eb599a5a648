// `omniloc demo`: the whole method on the built-in synthetic building, in one command (the README's first).
#include <chrono>
#include <csignal>
#include <cstdio>
#include <filesystem>

#include "engine/threading.h"
#include "localization/pipeline.h"
#include "localization/prepare.h"
#include "localization/synth/synth.h"
#include "tools/cli.h"
#include "tools/progress.h"

namespace {

using namespace omniloc;
namespace fs = std::filesystem;

const char* kUsage = R"(usage: omniloc demo [--out DIR] [--small] [--arch mobilenet_v3_large] [--epochs N] [--lr LR]
                   [--height H --width W] [--seed S] [--threads T]

Generates the synthetic building (raw COLD sequences: cloudy training run, cloudy / night / sunny test runs),
prepares it the paper's way (unwrapping, 20 cm spacing, validation interleaved), trains MobileNetV3-Large from
scratch, builds the visual map from the training images, evaluates cloudy / night / sunny and writes the HTML
report. Everything goes under DIR (default ./omniloc-demo); the last line says where the report is.

Defaults are chosen to finish in about ten minutes on two cores: panoramas are rendered at the paper's 512x128
and fed to the network at --height 64 --width 256 (a quarter of the pixels; the paper's size is --height 128
--width 512), the paper's 30 epochs, --lr 0.01 (training from scratch needs a larger step than the paper's
fine-tuning from ImageNet at 1e-3). On two idle cores that is about 7 minutes. --small is the test suite's
quick path.)";

void on_signal(int) { request_training_stop(); }

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

int run_demo(const std::vector<std::string>& args) {
  cli::ArgParser a(args, {"out", "arch", "epochs", "lr", "height", "width", "seed", "threads", "batch"}, {"small"});
  if (!a.positionals().empty()) throw cli::UsageError("unexpected argument '" + a.positionals()[0] + "'");
  cli::apply_threads(a);
  const bool small = a.flag("small");
  const fs::path out = fs::absolute(a.get("out", "omniloc-demo"));
  const uint64_t seed = static_cast<uint64_t>(a.get_int64("seed", 1));
  const auto t0 = std::chrono::steady_clock::now();
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  cli::ProgressLine line;
  auto step = [&](const std::string& s) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "[%6.1f s] ", seconds_since(t0));
    line.update(buf + s, true);
  };

  // 1. The building, as raw COLD sequences.
  const fs::path raw = out / "cold";
  if (!fs::exists(raw / "seq1_cloudy1" / "localization" / "places.lst")) {
    step("rendering the synthetic building into " + raw.string());
    synth::SynthOptions so;
    so.out_dir = raw.string();
    so.seed = seed;
    so.small = small;
    so.write_panoramas = false;
    for (const auto& r : synth::generate_synthetic_building(so))
      step("  " + r.name + ": " + std::to_string(r.frames) + " omnidirectional images");
  } else {
    step("using the building already rendered in " + raw.string());
  }

  // 2. The paper's prepared layout.
  const fs::path data = out / "data";
  if (!fs::exists(data / "TestSunny")) {
    step("preparing (unwrap, 0.2 m spacing, validation, test conditions) into " + data.string());
    PrepareOptions po;
    po.train_sequence = (raw / "seq1_cloudy1").string();
    for (const char* s : {"seq1_cloudy2", "seq1_night1", "seq1_sunny1"}) po.test_sequences.push_back((raw / s).string());
    po.out_root = data.string();
    po.overwrite = true;
    po.spacing = small ? 0.5 : 0.2;  // --small: about 90 training images, for the test suite
    const PrepareReport pr = prepare_dataset(po);
    for (const auto& s : pr.splits) step("  " + s.split + ": " + std::to_string(s.total) + " panoramas");
  } else {
    step("using the prepared data in " + data.string());
  }

  // 3. Training.
  const fs::path model = out / "model.safetensors";
  if (!fs::exists(model)) {
    TrainJob job;
    job.data_root = data.string();
    job.arch = a.get("arch", "mobilenet_v3_large");
    job.scratch = true;
    job.input_height = a.get_int("height", 64);
    job.input_width = a.get_int("width", 256);
    job.out_model = model.string();
    job.options.epochs = a.get_int("epochs", small ? 3 : 30);
    job.options.batch_size = a.get_int("batch", 16);
    job.options.lr = static_cast<float>(a.get_double("lr", 0.01));
    job.options.seed = seed;
    job.options.resume = true;
    step("training " + job.arch + " from scratch at 3x" + std::to_string(job.input_height) + "x" +
         std::to_string(job.input_width) + " for up to " + std::to_string(job.options.epochs) + " epochs on " +
         std::to_string(num_threads()) + " threads");
    const TrainJobResult r = run_training(
        job,
        [&](const TrainProgress& p) {
          char buf[200];
          std::snprintf(buf, sizeof buf, "  epoch %d/%d %s %s loss %.3f acc %.3f ETA %s", p.epoch, p.epochs,
                        cli::progress_bar(static_cast<double>(p.batch) / std::max<size_t>(p.batches, 1)).c_str(),
                        p.phase.c_str(), p.loss, p.accuracy, cli::format_duration(p.eta_seconds).c_str());
          line.update(buf);
        },
        [&](const EpochRecord& e) {
          char buf[200];
          std::snprintf(buf, sizeof buf, "  epoch %d: train loss %.3f acc %.3f, validation acc %.3f%s (%.0f s)",
                        e.epoch, e.train_loss, e.train_accuracy, e.val_accuracy, e.best ? " best" : "", e.seconds);
          step(buf);
        });
    if (!r.result.finished) {
      step("interrupted: rerun the same command to continue from the checkpoint");
      return 130;
    }
  } else {
    step("using the trained model " + model.string());
  }

  // 4. The visual map, from the training images.
  const fs::path map = out / "map.safetensors";
  if (!fs::exists(map)) {
    step("building the visual map from TrainingBaseline");
    LoadedModel m = load_model(model.string());
    const auto rooms = model_room_names(m.meta);
    DatasetOptions opt;
    opt.room_names = &rooms;
    build_visual_map(*m.net, m.meta, load_dataset((data / "TrainingBaseline").string(), opt)).save(map.string());
  }

  // 5. Evaluation and report.
  step("localizing every test image (cloudy, night, sunny)");
  EvalJob ej;
  ej.model_path = model.string();
  ej.map_path = map.string();
  ej.data_root = data.string();
  ej.out_dir = (out / "eval").string();
  const EvaluationResult ev = run_evaluation(ej, [&](size_t done, size_t total) {
    line.update("  " + std::to_string(done) + "/" + std::to_string(total) + " " +
                cli::progress_bar(static_cast<double>(done) / std::max<size_t>(total, 1)));
  });
  line.finish();
  std::printf("%s", format_results_table(ev).c_str());
  step("done");
  std::printf("report: %s\n", (out / "eval" / "report.html").string().c_str());
  return 0;
}

const cli::Command kDemo{{"demo", "the whole method on the synthetic building: synth, prepare, train, map, eval",
                          kUsage, run_demo}};

}  // namespace
