// `omniloc prepare`: raw COLD sequences -> the prepared layout (localization/prepare.h).
#include <chrono>
#include <cstdio>
#include <sstream>

#include "engine/threading.h"
#include "localization/prepare.h"
#include "tools/cli.h"

namespace {

std::pair<double, double> parse_pair(const std::string& text, const std::string& option) {
  std::istringstream in(text);
  double a, b;
  char comma;
  if (!(in >> a >> comma >> b) || comma != ',' || !in.eof())
    throw omniloc::cli::UsageError("--" + option + " expects two numbers as A,B, got '" + text + "'");
  return {a, b};
}

int run_prepare(const std::vector<std::string>& args) {
  // --test takes one or more sequences: the ones after the first arrive as positionals.
  omniloc::cli::ArgParser parsed(args, {"train", "test", "out", "spacing", "center", "radii", "threads"},
                                 {"estimate", "overwrite"});
  omniloc::cli::apply_threads(parsed);
  omniloc::PrepareOptions o;
  o.train_sequence = parsed.required("train");
  o.test_sequences.push_back(parsed.required("test"));
  for (const auto& p : parsed.positionals()) o.test_sequences.push_back(p);
  o.out_root = parsed.required("out");
  o.spacing = parsed.get_double("spacing", 0.2);
  if (!(o.spacing > 0)) throw omniloc::cli::UsageError("--spacing must be > 0 metres");
  if (parsed.has("center") != parsed.has("radii"))
    throw omniloc::cli::UsageError("--center and --radii go together");
  if (parsed.has("center")) {
    const auto [cx, cy] = parse_pair(parsed.required("center"), "center");
    const auto [r0, r1] = parse_pair(parsed.required("radii"), "radii");
    o.center_x = cx;
    o.center_y = cy;
    o.inner_radius = r0;
    o.outer_radius = r1;
  }
  o.estimate_circle = parsed.flag("estimate");
  o.overwrite = parsed.flag("overwrite");

  const auto start = std::chrono::steady_clock::now();
  const auto report = omniloc::prepare_dataset(o);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  for (const auto& [seq, p] : report.unwrap_used)
    std::printf("unwrap %s: centre (%.2f, %.2f), radii %.2f..%.2f, first column %.2f deg%s (%s)\n", seq.c_str(),
                p.center_x, p.center_y, p.inner_radius, p.outer_radius, p.first_column_deg,
                p.clockwise ? ", clockwise" : "", report.unwrap_source.at(seq).c_str());
  size_t total = 0;
  for (const auto& s : report.splits) {
    std::printf("%-16s %6zu images:", s.split.c_str(), s.total);
    for (const auto& [room, n] : s.per_room) std::printf(" %s %zu", room.c_str(), n);
    std::printf("\n");
    total += s.total;
  }
  std::printf("wrote %zu panoramas to %s in %.1f s with %d threads\n", total, o.out_root.c_str(), secs,
              omniloc::num_threads());
  return 0;
}

const omniloc::cli::Command kPrepare{
    {"prepare", "unwrap raw COLD sequences into the prepared layout (TrainingBaseline, Validation, Test*)",
     "usage: omniloc prepare --train SEQ --test SEQ [SEQ...] --out ROOT [--spacing 0.2]\n"
     "                       [--center X,Y --radii R0,R1 | --estimate] [--overwrite] [--threads N]\n"
     "  SEQ is a COLD sequence folder (omni_cam/, localization/places.lst). The training run is downsampled to\n"
     "  about --spacing metres between frames (TrainingBaseline) with a Validation set interleaved; every frame\n"
     "  of each test run goes to TestCloudy/TestNight/TestSunny by the condition in its folder name.\n"
     "  Mirror circle: --center/--radii, else <seq>/camera.json, else estimated (--estimate forces that).",
     run_prepare}};

}  // namespace
