#include <unistd.h>

#include <chrono>
#include <cstdio>

#include "tools/progress.h"

namespace omniloc::cli {

namespace {
double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }
}  // namespace

ProgressLine::ProgressLine() : tty_(isatty(fileno(stderr))) {}

void ProgressLine::update(const std::string& text, bool final) {
  if (!tty_) {
    if (final) std::fprintf(stderr, "%s\n", text.c_str());
    return;
  }
  const double t = now();
  if (!final && t - last_ < 0.1) return;
  last_ = t;
  std::string padded = text;
  if (padded.size() < last_len_) padded.append(last_len_ - padded.size(), ' ');
  last_len_ = text.size();
  std::fprintf(stderr, "\r%s", padded.c_str());
  if (final) {
    std::fprintf(stderr, "\n");
    last_len_ = 0;
  }
  std::fflush(stderr);
}

void ProgressLine::finish() {
  if (tty_ && last_len_) std::fprintf(stderr, "\n");
  last_len_ = 0;
}

std::string progress_bar(double fraction, int width) {
  if (fraction < 0) fraction = 0;
  if (fraction > 1) fraction = 1;
  const int filled = static_cast<int>(fraction * width + 0.5);
  return "[" + std::string(filled, '#') + std::string(width - filled, '.') + "]";
}

std::string format_duration(double seconds) {
  if (seconds < 0 || seconds > 1e7) return "--:--";
  const long s = static_cast<long>(seconds + 0.5);
  char buf[32];
  if (s >= 3600) std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", s / 3600, (s / 60) % 60, s % 60);
  else std::snprintf(buf, sizeof buf, "%ld:%02ld", s / 60, s % 60);
  return buf;
}

}  // namespace omniloc::cli
