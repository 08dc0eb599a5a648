#include "localization/experiment.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "localization/report.h"

namespace omniloc {

namespace fs = std::filesystem;
using nlohmann::json;

std::string run_folder_name(const std::string& train_set) {
  std::string out;
  for (char c : fs::path(train_set).lexically_normal().string()) out += (c == '/' || c == '\\' || c == ':') ? '_' : c;
  return out;
}

ExperimentConfig parse_experiment_config(const std::string& text, const std::string& where) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    throw std::invalid_argument(where + ": not valid JSON: " + e.what());
  }
  auto fail = [&](const std::string& what) { return std::invalid_argument(where + ": " + what); };
  if (!j.is_object()) throw fail("the config must be a JSON object");
  static const std::vector<std::string> known = {"data", "backbones", "train_sets", "conditions", "map_set",
                                                 "val_set", "train", "input"};
  for (auto it = j.begin(); it != j.end(); ++it)
    if (std::find(known.begin(), known.end(), it.key()) == known.end()) throw fail("unknown field '" + it.key() + "'");
  ExperimentConfig c;
  try {
    c.data_root = j.at("data").get<std::string>();
    for (const auto& b : j.at("backbones")) {
      ExperimentBackbone eb;
      eb.arch = b.at("arch").get<std::string>();
      eb.init = b.value("init", std::string());
      eb.scratch = b.value("scratch", false);
      if (eb.scratch == !eb.init.empty())
        throw fail("backbone " + eb.arch + ": give exactly one of \"init\" and \"scratch\": true");
      c.backbones.push_back(eb);
    }
    if (j.contains("train_sets")) c.train_sets = j["train_sets"].get<std::vector<std::string>>();
    if (j.contains("conditions")) c.conditions = j["conditions"].get<std::vector<std::string>>();
    c.map_set = j.value("map_set", c.map_set);
    c.val_set = j.value("val_set", c.val_set);
    if (j.contains("train")) {
      const json& t = j["train"];
      c.train.epochs = t.value("epochs", c.train.epochs);
      c.train.batch_size = t.value("batch", c.train.batch_size);
      c.train.lr = t.value("lr", c.train.lr);
      c.train.momentum = t.value("momentum", c.train.momentum);
      c.train.weight_decay = t.value("weight_decay", c.train.weight_decay);
      c.train.seed = t.value("seed", c.train.seed);
      c.train.bn_recalibrate = t.value("bn_recalibrate", c.train.bn_recalibrate);
    }
    if (j.contains("input")) {
      c.input_height = j["input"].value("height", c.input_height);
      c.input_width = j["input"].value("width", c.input_width);
    }
  } catch (const json::exception& e) {
    throw fail(std::string("bad field: ") + e.what());
  }
  if (c.backbones.empty()) throw fail("no backbones");
  if (c.train_sets.empty()) throw fail("no train_sets");
  if (c.conditions.empty()) throw fail("no conditions");
  if (c.train.epochs < 1 || c.train.batch_size < 1 || c.train.lr <= 0) throw fail("train: epochs, batch, lr must be positive");
  for (const auto& b : c.backbones) create_backbone(b.arch, 2);  // an unknown arch fails here, listing the known
  return c;
}

ExperimentConfig load_experiment_config(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument("cannot read the experiment config " + path);
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_experiment_config(ss.str(), path);
}

namespace {

ErrorStats stats_from_json(const json& j) {
  ErrorStats s;
  s.count = j.value("count", size_t{0});
  s.room_accuracy = j.at("room_accuracy").get<double>();
  s.mae_m = j.at("mae_m").get<double>();
  s.std_m = j.value("std_m", 0.0);
  s.rmse_m = j.at("rmse_m").get<double>();
  s.median_m = j.value("median_m", 0.0);
  s.p95_m = j.value("p95_m", 0.0);
  s.mean_ms = j.value("mean_ms", 0.0);
  s.within_0_5m = j.value("within_0_5m", 0.0);
  s.within_1m = j.value("within_1m", 0.0);
  return s;
}

std::map<std::string, ErrorStats> read_results(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  json j;
  try {
    in >> j;
  } catch (const json::exception& e) {
    throw std::runtime_error(path + ": " + e.what());
  }
  std::map<std::string, ErrorStats> out;
  for (auto it = j.begin(); it != j.end(); ++it) out[it.key()] = stats_from_json(it.value());
  return out;
}

void say(const ExperimentEvents& ev, const std::string& s) {
  if (ev.message) ev.message(s);
}

}  // namespace

std::vector<ExperimentRun> run_experiment(const ExperimentConfig& config, const std::string& out_dir,
                                          const ExperimentEvents& events) {
  std::vector<ExperimentRun> runs;
  fs::create_directories(out_dir);
  for (const auto& b : config.backbones) {
    for (const auto& ts : config.train_sets) {
      ExperimentRun run;
      run.arch = b.arch;
      run.train_set = ts;
      run.dir = (fs::path(out_dir) / b.arch / run_folder_name(ts)).string();
      const fs::path results = fs::path(run.dir) / "eval" / "results.json";
      if (fs::exists(results)) {
        run.skipped = true;
        run.stats = read_results(results.string());
        say(events, b.arch + " / " + ts + ": done already, skipped");
        runs.push_back(run);
        continue;
      }
      fs::create_directories(run.dir);
      const std::string model = (fs::path(run.dir) / "model.safetensors").string();
      const std::string map = (fs::path(run.dir) / "map.safetensors").string();
      if (!fs::exists(model)) {
        say(events, b.arch + " / " + ts + ": training");
        TrainJob job;
        job.data_root = config.data_root;
        job.train_set = ts;
        job.val_set = config.val_set;
        job.arch = b.arch;
        job.init_model = b.init;
        job.scratch = b.scratch;
        job.input_height = config.input_height;
        job.input_width = config.input_width;
        job.options = config.train;
        job.options.resume = true;
        job.out_model = model;
        const TrainJobResult r = run_training(job, events.train_progress, events.epoch_done);
        if (!r.result.finished) throw std::runtime_error("training of " + b.arch + " / " + ts + " was interrupted");
      }
      if (!fs::exists(map)) {
        say(events, b.arch + " / " + ts + ": building the map from " + config.map_set);
        LoadedModel m = load_model(model);
        const std::vector<std::string> rooms = model_room_names(m.meta);
        DatasetOptions opt;
        opt.room_names = &rooms;
        opt.allow_empty_rooms = true;
        const Dataset images = load_dataset(resolve_split(config.data_root, config.map_set), opt);
        build_visual_map(*m.net, m.meta, images).save(map);
      }
      say(events, b.arch + " / " + ts + ": evaluating");
      EvalJob ej;
      ej.model_path = model;
      ej.map_path = map;
      ej.data_root = config.data_root;
      ej.conditions = config.conditions;
      ej.out_dir = (fs::path(run.dir) / "eval").string();
      const EvaluationResult er = run_evaluation(ej);
      run.stats = er.stats;
      runs.push_back(run);
      write_experiment_outputs(config, runs, out_dir);  // tables so far, after every run
    }
  }
  write_experiment_outputs(config, runs, out_dir);
  return runs;
}

std::string experiment_tables_markdown(const ExperimentConfig& config, const std::vector<ExperimentRun>& runs) {
  std::ostringstream md;
  char buf[64];
  auto cell = [&](const ExperimentRun& r, const std::string& cond, bool accuracy) {
    auto it = r.stats.find(cond);
    if (it == r.stats.end()) return std::string("-");
    if (accuracy) std::snprintf(buf, sizeof buf, "%.1f%%", 100 * it->second.room_accuracy);
    else std::snprintf(buf, sizeof buf, "%.3f", it->second.mae_m);
    return std::string(buf);
  };
  for (bool accuracy : {true, false}) {
    for (const auto& ts : config.train_sets) {
      md << "\n### " << (accuracy ? "Room accuracy" : "MAE (m)") << " by backbone and condition, trained on " << ts
         << "\n\n| backbone |";
      for (const auto& c : config.conditions) md << ' ' << c << " |";
      md << " all |\n|---|";
      for (size_t i = 0; i <= config.conditions.size(); ++i) md << "---|";
      md << '\n';
      for (const auto& r : runs) {
        if (r.train_set != ts) continue;
        md << "| " << r.arch << " |";
        for (const auto& c : config.conditions) md << ' ' << cell(r, c, accuracy) << " |";
        md << ' ' << cell(r, "all", accuracy) << " |\n";
      }
    }
    if (config.train_sets.size() > 1) {
      for (const auto& b : config.backbones) {
        md << "\n### " << (accuracy ? "Room accuracy" : "MAE (m)") << " by training set, " << b.arch
           << "\n\n| training set |";
        for (const auto& c : config.conditions) md << ' ' << c << " |";
        md << " all |\n|---|";
        for (size_t i = 0; i <= config.conditions.size(); ++i) md << "---|";
        md << '\n';
        for (const auto& r : runs) {
          if (r.arch != b.arch) continue;
          md << "| " << r.train_set << " |";
          for (const auto& c : config.conditions) md << ' ' << cell(r, c, accuracy) << " |";
          md << ' ' << cell(r, "all", accuracy) << " |\n";
        }
      }
    }
  }
  return md.str();
}

void write_experiment_outputs(const ExperimentConfig& config, const std::vector<ExperimentRun>& runs,
                              const std::string& out_dir) {
  const std::string md = "# omniloc experiment\n" + experiment_tables_markdown(config, runs);
  auto write = [&](const std::string& name, const std::string& text) {
    const fs::path p = fs::path(out_dir) / name;
    std::ofstream out(p.string() + ".tmp", std::ios::binary);
    out << text;
    out.close();
    if (!out) throw std::runtime_error("cannot write " + p.string());
    fs::rename(p.string() + ".tmp", p);
  };
  write("tables.md", md);
  std::ostringstream csv;
  csv << "arch,train_set,condition,count,room_accuracy,mae_m,std_m,rmse_m,median_m,p95_m,mean_ms\n";
  json summary = json::array();
  for (const auto& r : runs) {
    json jr = {{"arch", r.arch}, {"train_set", r.train_set}, {"dir", r.dir}};
    for (const auto& [cond, s] : r.stats) {
      csv << r.arch << ',' << r.train_set << ',' << cond << ',' << s.count << ',' << s.room_accuracy << ',' << s.mae_m
          << ',' << s.std_m << ',' << s.rmse_m << ',' << s.median_m << ',' << s.p95_m << ',' << s.mean_ms << '\n';
      jr["results"][cond] = {{"room_accuracy", s.room_accuracy}, {"mae_m", s.mae_m}, {"rmse_m", s.rmse_m},
                             {"median_m", s.median_m},           {"p95_m", s.p95_m}, {"mean_ms", s.mean_ms}};
    }
    summary.push_back(jr);
  }
  write("tables.csv", csv.str());
  write("summary.json", summary.dump(2) + "\n");

  // One page for the grid: the tables, and a link to each run's own report.
  std::ostringstream h;
  h << "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>omniloc experiment</title><style>"
       "body{font-family:system-ui,sans-serif;margin:24px auto;max-width:1000px}table{border-collapse:collapse}"
       "td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f4f4f4}</style></head><body>"
       "<h1>omniloc experiment</h1>";
  for (bool accuracy : {true, false}) {
    h << "<h2>" << (accuracy ? "Room accuracy" : "MAE (m)") << "</h2><table><tr><th>backbone</th><th>training "
         "set</th>";
    for (const auto& c : config.conditions) h << "<th>" << c << "</th>";
    h << "<th>all</th><th>report</th></tr>";
    for (const auto& r : runs) {
      h << "<tr><th>" << r.arch << "</th><th>" << r.train_set << "</th>";
      std::vector<std::string> cols = config.conditions;
      cols.push_back("all");
      for (const auto& c : cols) {
        auto it = r.stats.find(c);
        char buf[64] = "-";
        if (it != r.stats.end()) {
          if (accuracy) std::snprintf(buf, sizeof buf, "%.1f%%", 100 * it->second.room_accuracy);
          else std::snprintf(buf, sizeof buf, "%.3f", it->second.mae_m);
        }
        h << "<td>" << buf << "</td>";
      }
      const std::string rel = fs::relative(fs::path(r.dir) / "eval" / "report.html", out_dir).string();
      h << "<td><a href=\"" << rel << "\">report</a></td></tr>";
    }
    h << "</table>";
  }
  h << "</body></html>\n";
  write("report.html", h.str());
}

}  // namespace omniloc
