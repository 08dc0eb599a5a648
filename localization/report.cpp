#include "localization/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

namespace omniloc {

namespace {

std::string escape_html(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string fmt(double v, int digits = 3) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

std::string base64(const std::vector<uint8_t>& data) {
  static const char* tbl = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((data.size() + 2) / 3 * 4);
  for (size_t i = 0; i < data.size(); i += 3) {
    uint32_t v = data[i] << 16;
    if (i + 1 < data.size()) v |= data[i + 1] << 8;
    if (i + 2 < data.size()) v |= data[i + 2];
    out += tbl[(v >> 18) & 63];
    out += tbl[(v >> 12) & 63];
    out += i + 1 < data.size() ? tbl[(v >> 6) & 63] : '=';
    out += i + 2 < data.size() ? tbl[v & 63] : '=';
  }
  return out;
}

// An <img> with the file embedded, or a note when it cannot be read (the report must still render).
std::string embedded_image(const std::string& path, const std::string& caption) {
  std::ifstream in(path, std::ios::binary);
  std::string html = "<figure>";
  if (in) {
    std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::string ext = std::filesystem::path(path).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
    const std::string mime = ext == ".png" ? "image/png" : "image/jpeg";
    html += "<img src=\"data:" + mime + ";base64," + base64(bytes) + "\" alt=\"" + escape_html(path) + "\">";
  } else {
    html += "<div class=\"missing\">image not found: " + escape_html(path) + "</div>";
  }
  return html + "<figcaption>" + escape_html(caption) + "</figcaption></figure>";
}

const char* kColors[] = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"};

std::string condition_color(size_t i) { return kColors[i % 7]; }

// ---- plots --------------------------------------------------------------------------------------------

std::string box_plot_svg(const EvaluationResult& ev) {
  const int w = 560, h = 320, left = 60, right = 20, top = 20, bottom = 50;
  std::vector<BoxStats> boxes;
  double ymax = 0.5;
  for (const auto& c : ev.conditions) {
    std::vector<double> e;
    for (const auto& r : ev.records)
      if (r.condition == c) e.push_back(r.error_m);
    boxes.push_back(box_stats(e));
    ymax = std::max(ymax, boxes.back().whisker_high);
    for (double o : boxes.back().outliers) ymax = std::max(ymax, o);
  }
  ymax *= 1.05;
  auto Y = [&](double v) { return top + (h - top - bottom) * (1.0 - v / ymax); };
  std::ostringstream s;
  s << "<svg viewBox=\"0 0 " << w << ' ' << h << "\" class=\"plot\">";
  for (int i = 0; i <= 5; ++i) {
    const double v = ymax * i / 5;
    s << "<line x1=\"" << left << "\" x2=\"" << w - right << "\" y1=\"" << Y(v) << "\" y2=\"" << Y(v)
      << "\" stroke=\"#ddd\"/><text x=\"" << left - 6 << "\" y=\"" << Y(v) + 4 << "\" text-anchor=\"end\">"
      << fmt(v, 2) << "</text>";
  }
  s << "<text x=\"14\" y=\"" << h / 2 << "\" transform=\"rotate(-90 14 " << h / 2
    << ")\" text-anchor=\"middle\">error (m)</text>";
  const double slot = static_cast<double>(w - left - right) / std::max<size_t>(boxes.size(), 1);
  for (size_t i = 0; i < boxes.size(); ++i) {
    const BoxStats& b = boxes[i];
    const double cx = left + slot * (i + 0.5), bw = std::min(80.0, slot * 0.5);
    const std::string col = condition_color(i);
    s << "<line x1=\"" << cx << "\" x2=\"" << cx << "\" y1=\"" << Y(b.whisker_low) << "\" y2=\"" << Y(b.q1)
      << "\" stroke=\"#333\"/>";
    s << "<line x1=\"" << cx << "\" x2=\"" << cx << "\" y1=\"" << Y(b.q3) << "\" y2=\"" << Y(b.whisker_high)
      << "\" stroke=\"#333\"/>";
    for (double wv : {b.whisker_low, b.whisker_high})
      s << "<line x1=\"" << cx - bw / 4 << "\" x2=\"" << cx + bw / 4 << "\" y1=\"" << Y(wv) << "\" y2=\"" << Y(wv)
        << "\" stroke=\"#333\"/>";
    s << "<rect x=\"" << cx - bw / 2 << "\" y=\"" << Y(b.q3) << "\" width=\"" << bw << "\" height=\""
      << std::max(0.5, Y(b.q1) - Y(b.q3)) << "\" fill=\"" << col << "\" fill-opacity=\"0.35\" stroke=\"" << col
      << "\"/>";
    s << "<line x1=\"" << cx - bw / 2 << "\" x2=\"" << cx + bw / 2 << "\" y1=\"" << Y(b.median) << "\" y2=\""
      << Y(b.median) << "\" stroke=\"#000\" stroke-width=\"2\"/>";
    for (double o : b.outliers)
      s << "<circle cx=\"" << cx << "\" cy=\"" << Y(o) << "\" r=\"2\" fill=\"none\" stroke=\"" << col << "\"/>";
    s << "<text x=\"" << cx << "\" y=\"" << h - bottom + 20 << "\" text-anchor=\"middle\">"
      << escape_html(ev.conditions[i]) << "</text>";
  }
  s << "</svg>";
  return s.str();
}

std::string confusion_matrix_html(const EvaluationResult& ev, const std::string& condition) {
  const auto& rooms = ev.room_names;
  std::map<std::string, size_t> index;
  for (size_t i = 0; i < rooms.size(); ++i) index[rooms[i]] = i;
  std::vector<std::vector<int>> m(rooms.size(), std::vector<int>(rooms.size(), 0));
  std::vector<int> row_total(rooms.size(), 0);
  for (const auto& r : ev.records) {
    if (!condition.empty() && r.condition != condition) continue;
    auto t = index.find(r.true_room), p = index.find(r.pred_room);
    if (t == index.end() || p == index.end()) continue;
    ++m[t->second][p->second];
    ++row_total[t->second];
  }
  std::ostringstream s;
  s << "<table class=\"confusion\"><tr><th>true \\ predicted</th>";
  for (const auto& r : rooms) s << "<th>" << escape_html(r) << "</th>";
  s << "<th>recall</th></tr>";
  for (size_t i = 0; i < rooms.size(); ++i) {
    s << "<tr><th>" << escape_html(rooms[i]) << "</th>";
    for (size_t j = 0; j < rooms.size(); ++j) {
      const double share = row_total[i] ? static_cast<double>(m[i][j]) / row_total[i] : 0.0;
      const int shade = static_cast<int>(255 - 200 * share);
      const std::string bg = i == j ? "rgb(" + std::to_string(shade) + ",255," + std::to_string(shade) + ")"
                                    : "rgb(255," + std::to_string(shade) + "," + std::to_string(shade) + ")";
      s << "<td style=\"background:" << (m[i][j] ? bg : "#fff") << "\">" << (m[i][j] ? std::to_string(m[i][j]) : "")
        << "</td>";
    }
    s << "<td>" << (row_total[i] ? fmt(100.0 * m[i][i] / row_total[i], 1) + "%" : "-") << "</td></tr>";
  }
  s << "</table>";
  return s.str();
}

std::string floor_plan_svg(const EvaluationResult& ev, const VisualMap* map, const std::string& condition) {
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  auto grow = [&](double x, double y) {
    x0 = std::min(x0, x);
    x1 = std::max(x1, x);
    y0 = std::min(y0, y);
    y1 = std::max(y1, y);
  };
  if (map)
    for (const auto& e : map->entries()) grow(e.x, e.y);
  for (const auto& r : ev.records) {
    grow(r.true_x, r.true_y);
    grow(r.est_x, r.est_y);
  }
  if (x0 > x1) return "<p>no positions</p>";
  const double pad = 0.5;
  x0 -= pad, y0 -= pad, x1 += pad, y1 += pad;
  const double w = 640, scale = w / std::max(x1 - x0, 1e-6), h = std::max(120.0, (y1 - y0) * scale);
  auto X = [&](double x) { return (x - x0) * scale; };
  auto Y = [&](double y) { return h - (y - y0) * scale; };  // y up, as a floor plan
  std::ostringstream s;
  s << "<svg viewBox=\"0 0 " << w << ' ' << h << "\" class=\"plan\">";
  if (map)
    for (const auto& e : map->entries())
      s << "<circle cx=\"" << X(e.x) << "\" cy=\"" << Y(e.y) << "\" r=\"1.5\" fill=\"#bbb\"/>";
  for (const auto& r : ev.records) {
    if (r.condition != condition) continue;
    if (r.error_m > 0.5)
      s << "<line x1=\"" << X(r.true_x) << "\" y1=\"" << Y(r.true_y) << "\" x2=\"" << X(r.est_x) << "\" y2=\""
        << Y(r.est_y) << "\" stroke=\"#d62728\" stroke-opacity=\"0.5\"/>";
  }
  for (const auto& r : ev.records) {
    if (r.condition != condition) continue;
    s << "<circle cx=\"" << X(r.true_x) << "\" cy=\"" << Y(r.true_y) << "\" r=\"2\" fill=\"#1f77b4\"/>";
    s << "<circle cx=\"" << X(r.est_x) << "\" cy=\"" << Y(r.est_y) << "\" r=\"2\" fill=\"none\" stroke=\""
      << (r.true_room == r.pred_room ? "#2ca02c" : "#d62728") << "\"/>";
  }
  const double bar = std::pow(10.0, std::floor(std::log10(std::max(x1 - x0, 1.0) / 4)));
  s << "<line x1=\"10\" y1=\"" << h - 10 << "\" x2=\"" << 10 + bar * scale << "\" y2=\"" << h - 10
    << "\" stroke=\"#000\" stroke-width=\"3\"/><text x=\"10\" y=\"" << h - 16 << "\">" << fmt(bar, 0)
    << " m</text></svg>";
  return s.str();
}

std::string training_curves_svg(const std::vector<EpochRecord>& history) {
  if (history.empty()) return "<p>No training log found.</p>";
  const int w = 560, h = 260, left = 50, right = 50, top = 20, bottom = 40;
  double lmax = 1e-9;
  for (const auto& e : history) lmax = std::max({lmax, e.train_loss, e.val_loss});
  const size_t n = history.size();
  auto X = [&](size_t i) { return left + (w - left - right) * (n > 1 ? static_cast<double>(i) / (n - 1) : 0.5); };
  auto YL = [&](double v) { return top + (h - top - bottom) * (1 - v / lmax); };
  auto YA = [&](double v) { return top + (h - top - bottom) * (1 - v); };
  auto line = [&](auto value, auto yf, const char* color, const char* dash) {
    std::ostringstream p;
    p << "<polyline fill=\"none\" stroke=\"" << color << "\" stroke-width=\"2\" stroke-dasharray=\"" << dash
      << "\" points=\"";
    for (size_t i = 0; i < n; ++i) p << X(i) << ',' << yf(value(history[i])) << ' ';
    p << "\"/>";
    return p.str();
  };
  std::ostringstream s;
  s << "<svg viewBox=\"0 0 " << w << ' ' << h << "\" class=\"plot\">";
  s << "<rect x=\"" << left << "\" y=\"" << top << "\" width=\"" << w - left - right << "\" height=\""
    << h - top - bottom << "\" fill=\"none\" stroke=\"#ccc\"/>";
  s << line([](const EpochRecord& e) { return e.train_loss; }, YL, "#1f77b4", "none");
  s << line([](const EpochRecord& e) { return e.val_loss; }, YL, "#1f77b4", "4 3");
  s << line([](const EpochRecord& e) { return e.train_accuracy; }, YA, "#2ca02c", "none");
  s << line([](const EpochRecord& e) { return e.val_accuracy; }, YA, "#2ca02c", "4 3");
  s << "<text x=\"" << left - 6 << "\" y=\"" << top + 4 << "\" text-anchor=\"end\">" << fmt(lmax, 2) << "</text>";
  s << "<text x=\"" << w - right + 6 << "\" y=\"" << top + 4 << "\">100%</text>";
  s << "<text x=\"" << w - right + 6 << "\" y=\"" << h - bottom << "\">0%</text>";
  s << "<text x=\"" << left << "\" y=\"" << h - 12 << "\">epoch 1</text><text x=\"" << w - right
    << "\" y=\"" << h - 12 << "\" text-anchor=\"end\">epoch " << history.back().epoch << "</text>";
  s << "<text x=\"" << w / 2 << "\" y=\"" << h - 12
    << "\" text-anchor=\"middle\" font-size=\"11\">blue: loss (left axis), green: accuracy (right); solid "
       "training, dashed validation</text>";
  s << "</svg>";
  return s.str();
}

}  // namespace

BoxStats box_stats(const std::vector<double>& values) {
  BoxStats b;
  if (values.empty()) return b;
  b.q1 = percentile(values, 25);
  b.median = percentile(values, 50);
  b.q3 = percentile(values, 75);
  const double iqr = b.q3 - b.q1, lo = b.q1 - 1.5 * iqr, hi = b.q3 + 1.5 * iqr;
  b.whisker_low = b.q3;
  b.whisker_high = b.q1;
  for (double v : values) {
    if (v < lo || v > hi) {
      b.outliers.push_back(v);
      continue;
    }
    b.whisker_low = std::min(b.whisker_low, v);
    b.whisker_high = std::max(b.whisker_high, v);
  }
  std::sort(b.outliers.begin(), b.outliers.end());
  return b;
}

std::vector<EpochRecord> read_training_log(const std::string& path) {
  std::vector<EpochRecord> out;
  std::ifstream in(path);
  if (!in) return out;
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty()) continue;
    try {
      const auto j = nlohmann::json::parse(line);
      EpochRecord e;
      e.epoch = j.at("epoch").get<int>();
      e.train_loss = j.at("train_loss").get<double>();
      e.train_accuracy = j.at("train_accuracy").get<double>();
      e.val_loss = j.value("val_loss", 0.0);
      e.val_accuracy = j.at("val_accuracy").get<double>();
      e.seconds = j.value("seconds", 0.0);
      e.images_per_second = j.value("images_per_second", 0.0);
      e.best = j.value("best", false);
      out.push_back(e);
    } catch (const std::exception& ex) {
      throw std::runtime_error("training log " + path + ":" + std::to_string(lineno) + ": " + ex.what());
    }
  }
  return out;
}

std::string render_report_html(const ReportInputs& in) {
  if (!in.evaluation) throw std::invalid_argument("render_report_html: no evaluation");
  const EvaluationResult& ev = *in.evaluation;
  std::ostringstream h;
  h << "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>" << escape_html(in.title)
    << "</title><style>"
       "body{font-family:system-ui,sans-serif;margin:24px auto;max-width:1100px;color:#222}"
       "table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
       "th{background:#f4f4f4}.plot{width:560px;max-width:100%}.plan{width:100%;border:1px solid #ccc}"
       "svg text{font-size:12px}.confusion td{min-width:34px;text-align:center}"
       "figure{display:inline-block;margin:4px}figure img{width:512px;max-width:100%;display:block}"
       "figcaption{font-size:12px}.pair{border-bottom:1px solid #eee;padding:6px 0}.missing{color:#a00}"
       "</style></head><body>";
  h << "<h1>" << escape_html(in.title) << "</h1>";
  if (!in.model_description.empty()) h << "<p>" << escape_html(in.model_description) << "</p>";

  h << "<h2>Results per lighting condition</h2><table><tr><th>condition</th><th>queries</th><th>room "
       "accuracy</th><th>MAE (m)</th><th>std (m)</th><th>RMSE (m)</th><th>median (m)</th><th>p95 (m)</th>"
       "<th>&le; 0.5 m</th><th>&le; 1 m</th><th>ms / query</th></tr>";
  std::vector<std::string> names = ev.conditions;
  names.push_back("all");
  for (const auto& n : names) {
    const ErrorStats& s = ev.stats.at(n);
    h << "<tr><th>" << escape_html(n) << "</th><td>" << s.count << "</td><td>" << fmt(100 * s.room_accuracy, 1)
      << "%</td><td>" << fmt(s.mae_m) << "</td><td>" << fmt(s.std_m) << "</td><td>" << fmt(s.rmse_m)
      << "</td><td>" << fmt(s.median_m) << "</td><td>" << fmt(s.p95_m) << "</td><td>"
      << fmt(100 * s.within_0_5m, 1) << "%</td><td>" << fmt(100 * s.within_1m, 1) << "%</td><td>"
      << fmt(s.mean_ms, 2) << "</td></tr>";
  }
  h << "</table>";

  h << "<h2>Localization error per condition</h2>" << box_plot_svg(ev)
    << "<p>Boxes: quartiles and median; whiskers: the last errors within 1.5 IQR; circles: outliers.</p>";

  h << "<h2>Room confusion matrix (all conditions)</h2>" << confusion_matrix_html(ev, "");
  for (const auto& c : ev.conditions) h << "<details><summary>" << escape_html(c) << "</summary>"
                                        << confusion_matrix_html(ev, c) << "</details>";

  h << "<h2>Floor plan: true and estimated positions</h2><p>Grey: map images. Blue dots: true query positions; "
       "rings: estimates (green when the room is right, red when wrong); red lines join errors over 0.5 m.</p>";
  for (const auto& c : ev.conditions) h << "<h3>" << escape_html(c) << "</h3>" << floor_plan_svg(ev, in.map, c);

  h << "<h2>Training</h2>" << training_curves_svg(in.training_history);

  h << "<h2>Worst queries</h2>";
  for (const auto& c : ev.conditions) {
    std::vector<const QueryRecord*> rs;
    for (const auto& r : ev.records)
      if (r.condition == c) rs.push_back(&r);
    std::sort(rs.begin(), rs.end(), [](auto* a, auto* b) { return a->error_m > b->error_m; });
    h << "<h3>" << escape_html(c) << "</h3>";
    for (int i = 0; i < in.worst_queries_per_condition && i < static_cast<int>(rs.size()); ++i) {
      const QueryRecord& r = *rs[i];
      h << "<div class=\"pair\">"
        << embedded_image(r.image, "query: " + r.true_room + " at (" + fmt(r.true_x, 2) + ", " + fmt(r.true_y, 2) +
                                       ")")
        << embedded_image(r.map_image, "retrieved: " + r.pred_room + " (p=" + fmt(r.probability, 2) + ") at (" +
                                           fmt(r.est_x, 2) + ", " + fmt(r.est_y, 2) + "), error " +
                                           fmt(r.error_m, 2) + " m")
        << "</div>";
    }
  }
  h << "<p style=\"color:#888\">Generated by omniloc.</p></body></html>\n";
  return h.str();
}

void write_report(const std::string& path, const ReportInputs& inputs) {
  const std::string html = render_report_html(inputs);
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) throw std::runtime_error("cannot write the report " + path);
    out << html;
    if (!out) throw std::runtime_error("error writing the report " + path);
  }
  std::filesystem::rename(tmp, path);
}

}  // namespace omniloc
