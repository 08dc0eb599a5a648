#include "models/profile.h"

#include "models/flops.h"

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "engine/autograd.h"
#include "engine/threading.h"
#include "layers/layer_trace.h"

namespace omniloc {

namespace {

// Wall time (steady_clock) or this process's CPU time, in milliseconds.
double now_ms(bool cpu_time) {
  if (cpu_time) {
    timespec ts{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
  }
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

struct TimedEvent {
  layer_trace::LayerEvent event;
  double ms = 0;
};

class Stopwatch : public layer_trace::Recorder {
 public:
  explicit Stopwatch(bool cpu_time) : cpu_time_(cpu_time) {}
  void start() {
    events.clear();
    last_ = now_ms(cpu_time_);
  }
  void on_layer(const layer_trace::LayerEvent& e) override {
    const double now = now_ms(cpu_time_);
    events.push_back({e, now - last_});
    last_ = now_ms(cpu_time_);  // the recorder's own bookkeeping is not charged to the next layer
  }
  std::vector<TimedEvent> events;

 private:
  bool cpu_time_;
  double last_ = 0;
};

double median_of(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double gflops_of(int64_t macs, double ms) { return ms > 0 ? 2.0 * static_cast<double>(macs) / (ms * 1e6) : 0.0; }

}  // namespace

ProfileReport profile_forward(Backbone& net, const Tensor& x, const ProfileOptions& options) {
  if (options.runs <= 0 || options.warmup < 0)
    throw std::invalid_argument("profile_forward: runs must be positive and warmup non-negative");
  ProfileReport r;
  r.arch = net.arch();
  r.input_shape = x.shape();
  r.threads = num_threads();
  r.runs = options.runs;

  std::map<const Module*, std::string> names;
  std::map<std::string, Module*> by_name;
  for (auto& [name, m] : net.named_modules()) {
    names.emplace(m, name);
    by_name.emplace(name, m);
  }

  NoGradGuard no_grad;
  for (int i = 0; i < options.warmup; ++i) net.forward(x);
  Stopwatch watch(options.cpu_time);
  r.cpu_time = options.cpu_time;
  std::vector<std::vector<TimedEvent>> runs;
  std::vector<double> forward_ms;
  for (int i = 0; i < options.runs; ++i) {
    layer_trace::TraceScope scope(watch);
    const double t0 = now_ms(options.cpu_time);
    watch.start();
    net.forward(x);
    forward_ms.push_back(now_ms(options.cpu_time) - t0);
    if (!runs.empty() && watch.events.size() != runs.front().size())
      throw std::runtime_error("profile_forward: " + r.arch + " reported a different number of layers per run");
    runs.push_back(watch.events);
  }
  r.forward_median_ms = median_of(forward_ms);

  std::map<std::string, ProfileGroup> groups;
  for (size_t i = 0; i < runs.front().size(); ++i) {
    const layer_trace::LayerEvent& e = runs.front()[i].event;
    ProfiledLayer l;
    auto it = names.find(e.module);
    l.name = it != names.end() ? it->second : "?";
    l.type = e.type;
    if (e.type == "Conv2d") {
      auto parent = by_name.find(parent_of(l.name));
      l.kind = conv_kind(e, parent != by_name.end() ? parent->second : nullptr);
    } else if (e.type == "Linear") {
      l.kind = "linear";
    }
    l.input_shape = e.input_shape;
    l.output_shape = e.output_shape;
    l.weight_shape = e.weight_shape;
    l.groups = e.groups;
    l.macs = e.macs;
    std::vector<double> t;
    for (const auto& run : runs) t.push_back(run[i].ms);
    l.median_ms = median_of(t);
    r.total_ms += l.median_ms;
    r.macs += l.macs;
    ProfileGroup& g = groups[l.kind.empty() ? l.type : l.kind];
    g.key = l.kind.empty() ? l.type : l.kind;
    g.calls += 1;
    g.macs += l.macs;
    g.ms += l.median_ms;
    r.layers.push_back(std::move(l));
  }
  for (auto& [k, g] : groups) r.by_kind.push_back(g);
  std::sort(r.by_kind.begin(), r.by_kind.end(), [](const ProfileGroup& a, const ProfileGroup& b) { return a.ms > b.ms; });
  return r;
}

std::string format_profile(const ProfileReport& r, int top, double peak_gflops) {
  std::ostringstream o;
  char line[320];
  std::snprintf(line, sizeof line,
                "%s  input %s  threads %d  %d runs (%s): forward median %.2f ms, layers sum %.2f ms, %.3f G MACs\n"
                "(a layer's time includes the unreported work just before it: residual adds, reshapes)\n\n",
                r.arch.c_str(), shape_to_string(r.input_shape).c_str(), r.threads, r.runs,
                r.cpu_time ? "process CPU time" : "wall time", r.forward_median_ms,
                r.total_ms, static_cast<double>(r.macs) / 1e9);
  o << line;
  std::snprintf(line, sizeof line, "%-18s %6s %10s %7s %10s %8s\n", "by kind", "calls", "ms", "share", "GFLOP/s",
                "% peak");
  o << line;
  for (const auto& g : r.by_kind) {
    const double gf = gflops_of(g.macs, g.ms);
    std::snprintf(line, sizeof line, "%-18s %6lld %10.3f %6.1f%% %10.1f %7.1f%%\n", g.key.c_str(),
                  static_cast<long long>(g.calls), g.ms, 100.0 * g.ms / r.total_ms, gf,
                  g.macs ? 100.0 * gf / peak_gflops : 0.0);
    o << line;
  }
  std::vector<const ProfiledLayer*> order;
  for (const auto& l : r.layers) order.push_back(&l);
  std::stable_sort(order.begin(), order.end(),
                   [](const ProfiledLayer* a, const ProfiledLayer* b) { return a->median_ms > b->median_ms; });
  if (top > 0 && static_cast<size_t>(top) < order.size()) order.resize(static_cast<size_t>(top));
  std::snprintf(line, sizeof line, "\n%-32s %-20s %-20s %-18s %4s %9s %8s %7s\n", "layer", "type", "input",
                "weight", "g", "ms", "GFLOP/s", "% peak");
  o << line;
  for (const ProfiledLayer* l : order) {
    const double gf = gflops_of(l->macs, l->median_ms);
    std::snprintf(line, sizeof line, "%-32s %-20s %-20s %-18s %4lld %9.3f %8.1f %6.1f%%\n", l->name.c_str(),
                  (l->kind.empty() ? l->type : l->type + "/" + l->kind).c_str(),
                  shape_to_string(l->input_shape).c_str(),
                  l->weight_shape.empty() ? "-" : shape_to_string(l->weight_shape).c_str(),
                  static_cast<long long>(l->groups), l->median_ms, gf, l->macs ? 100.0 * gf / peak_gflops : 0.0);
    o << line;
  }
  return o.str();
}

std::string profile_json(const ProfileReport& r, double peak_gflops) {
  nlohmann::ordered_json j;
  j["arch"] = r.arch;
  j["input_shape"] = r.input_shape;
  j["threads"] = r.threads;
  j["runs"] = r.runs;
  j["clock"] = r.cpu_time ? "process_cpu" : "wall";
  j["forward_median_ms"] = r.forward_median_ms;
  j["layers_total_ms"] = r.total_ms;
  j["macs"] = r.macs;
  j["peak_gflops"] = peak_gflops;
  for (const auto& g : r.by_kind)
    j["by_kind"].push_back({{"kind", g.key}, {"calls", g.calls}, {"macs", g.macs}, {"ms", g.ms},
                            {"gflops", gflops_of(g.macs, g.ms)}});
  j["layers"] = nlohmann::ordered_json::array();
  for (const auto& l : r.layers)
    j["layers"].push_back({{"name", l.name}, {"type", l.type}, {"kind", l.kind}, {"input_shape", l.input_shape},
                           {"output_shape", l.output_shape}, {"weight_shape", l.weight_shape},
                           {"groups", l.groups}, {"macs", l.macs}, {"median_ms", l.median_ms},
                           {"gflops", gflops_of(l.macs, l.median_ms)}});
  return j.dump(2);
}

}  // namespace omniloc
