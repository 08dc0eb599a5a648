#include "localization/evaluate.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "imaging/image.h"

namespace omniloc {

EvaluationResult evaluate_localization(Localizer& localizer, const std::vector<ConditionSet>& sets,
                                       const std::function<void(size_t, size_t)>& on_query) {
  EvaluationResult result;
  result.room_names = localizer.map().room_names();
  size_t total = 0, done = 0;
  for (const auto& s : sets) total += s.data.samples.size();
  std::vector<QueryRecord> all;
  for (const auto& set : sets) {
    result.conditions.push_back(set.name);
    std::vector<QueryRecord> records;
    for (const Sample& q : set.data.samples) {
      const Image img = read_image(q.path);
      const Localization r = localizer.localize(img);
      QueryRecord rec;
      rec.condition = set.name;
      rec.image = q.path;
      rec.true_room = q.room_name;
      rec.pred_room = r.room_name;
      rec.true_x = q.x;
      rec.true_y = q.y;
      rec.est_x = r.x;
      rec.est_y = r.y;
      rec.error_m = std::hypot(rec.est_x - rec.true_x, rec.est_y - rec.true_y);
      rec.probability = r.probability;
      rec.map_image = r.map_image;
      rec.network_ms = r.network_ms;
      rec.search_ms = r.search_ms;
      records.push_back(rec);
      if (on_query) on_query(++done, total);
    }
    result.stats[set.name] = compute_error_stats(records);
    all.insert(all.end(), records.begin(), records.end());
  }
  result.stats["all"] = compute_error_stats(all);
  result.records = std::move(all);
  return result;
}

namespace {
nlohmann::json stats_json(const ErrorStats& s) {
  return {{"count", s.count},           {"room_accuracy", s.room_accuracy}, {"mae_m", s.mae_m},
          {"variance_m2", s.variance_m2}, {"std_m", s.std_m},               {"mse_m2", s.mse_m2},
          {"rmse_m", s.rmse_m},         {"median_m", s.median_m},           {"p95_m", s.p95_m},
          {"max_m", s.max_m},           {"within_0_5m", s.within_0_5m},     {"within_1m", s.within_1m},
          {"mean_ms", s.mean_ms},       {"mean_network_ms", s.mean_network_ms},
          {"mean_search_ms", s.mean_search_ms}};
}

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

void write_text(const std::filesystem::path& path, const std::string& text) {
  const auto tmp = path.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) throw std::runtime_error("cannot write " + path.string());
    out << text;
    if (!out) throw std::runtime_error("error writing " + path.string());
  }
  std::filesystem::rename(tmp, path);
}
}  // namespace

std::string format_results_table(const EvaluationResult& result) {
  std::ostringstream os;
  char line[256];
  std::snprintf(line, sizeof line, "%-12s %7s %9s %8s %8s %8s %8s %8s %8s %9s\n", "condition", "queries",
                "room acc", "MAE m", "std m", "RMSE m", "median", "p95 m", "<0.5 m", "ms/query");
  os << line;
  auto row = [&](const std::string& name) {
    const ErrorStats& s = result.stats.at(name);
    std::snprintf(line, sizeof line, "%-12s %7zu %8.1f%% %8.3f %8.3f %8.3f %8.3f %8.3f %7.1f%% %9.2f\n",
                  name.c_str(), s.count, 100 * s.room_accuracy, s.mae_m, s.std_m, s.rmse_m, s.median_m, s.p95_m,
                  100 * s.within_0_5m, s.mean_ms);
    os << line;
  };
  for (const auto& c : result.conditions) row(c);
  row("all");
  return os.str();
}

std::string write_evaluation(const EvaluationResult& result, const std::string& dir) {
  namespace fs = std::filesystem;
  fs::create_directories(dir);
  nlohmann::json j;
  for (const auto& [name, s] : result.stats) j[name] = stats_json(s);
  write_text(fs::path(dir) / "results.json", j.dump(2) + "\n");

  std::ostringstream csv;
  csv << "condition,count,room_accuracy,mae_m,variance_m2,std_m,mse_m2,rmse_m,median_m,p95_m,within_0_5m,"
         "within_1m,mean_ms\n";
  std::vector<std::string> names = result.conditions;
  names.push_back("all");
  for (const auto& n : names) {
    const ErrorStats& s = result.stats.at(n);
    csv << n << ',' << s.count << ',' << s.room_accuracy << ',' << s.mae_m << ',' << s.variance_m2 << ','
        << s.std_m << ',' << s.mse_m2 << ',' << s.rmse_m << ',' << s.median_m << ',' << s.p95_m << ','
        << s.within_0_5m << ',' << s.within_1m << ',' << s.mean_ms << '\n';
  }
  write_text(fs::path(dir) / "results.csv", csv.str());

  std::ostringstream errors;
  errors.precision(9);
  errors << "condition,image,true_room,pred_room,true_x,true_y,est_x,est_y,error_m,probability,map_image,"
            "network_ms,search_ms\n";
  for (const auto& r : result.records)
    errors << csv_field(r.condition) << ',' << csv_field(r.image) << ',' << csv_field(r.true_room) << ','
           << csv_field(r.pred_room) << ',' << r.true_x << ',' << r.true_y << ',' << r.est_x << ',' << r.est_y
           << ',' << r.error_m << ',' << r.probability << ',' << csv_field(r.map_image) << ',' << r.network_ms
           << ',' << r.search_ms << '\n';
  write_text(fs::path(dir) / "errors.csv", errors.str());
  return format_results_table(result);
}

}  // namespace omniloc
