// `omniloc synth`: render the synthetic building into raw COLD sequences (localization/synth/synth.h).
#include <chrono>
#include <cstdio>

#include "engine/threading.h"
#include "localization/synth/synth.h"
#include "tools/cli.h"

namespace {

int run_synth(const std::vector<std::string>& args) {
  omniloc::cli::ArgParser parsed(args, {"out", "seed", "threads", "quality"}, {"small", "no-pano"});
  if (!parsed.positionals().empty()) throw omniloc::cli::UsageError("unexpected argument '" + parsed.positionals()[0] + "'");
  omniloc::cli::apply_threads(parsed);
  omniloc::synth::SynthOptions o;
  o.out_dir = parsed.required("out");
  o.seed = static_cast<uint64_t>(parsed.get_int64("seed", 1));
  o.small = parsed.flag("small");
  o.write_panoramas = !parsed.flag("no-pano");
  o.jpeg_quality = parsed.get_int("quality", 92);
  if (o.jpeg_quality < 1 || o.jpeg_quality > 100) throw omniloc::cli::UsageError("--quality must be 1..100");
  const auto start = std::chrono::steady_clock::now();
  const auto results = omniloc::synth::generate_synthetic_building(o);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const auto building = omniloc::synth::make_freiburg_like_building(o.seed);
  for (const auto& r : results) {
    std::printf("%-14s %5zu frames, %6.1f m:", r.name.c_str(), r.frames, r.path_length_m);
    for (size_t i = 0; i < r.frames_per_room.size(); ++i)
      std::printf(" %s %zu", building.rooms[i].name.c_str(), r.frames_per_room[i]);
    std::printf("\n");
  }
  std::printf("wrote %s (floor_plan.png, %zu sequences) in %.1f s with %d threads\n", o.out_dir.c_str(),
              results.size(), secs, omniloc::num_threads());
  return 0;
}

const omniloc::cli::Command kSynth{{"synth", "render the synthetic building as raw COLD sequences (cloudy, night, sunny)",
                                    "usage: omniloc synth --out DIR [--seed S] [--small] [--no-pano] [--quality Q] "
                                    "[--threads N]\n"
                                    "  Writes DIR/seq1_{cloudy1,cloudy2,night1,sunny1}/{omni_cam,pano,localization/"
                                    "places.lst,camera.json}\n"
                                    "  and DIR/floor_plan.png. --small: a short tour for tests (a few seconds).\n"
                                    "  --no-pano: skip the renderer-side panoramas. Deterministic for a seed.",
                                    run_synth}};

}  // namespace
