// A one-line progress bar on a terminal (redrawn in place), plain lines otherwise (logs, CI).
#pragma once

#include <string>

namespace omniloc::cli {

class ProgressLine {
 public:
  ProgressLine();
  // Redraws the line (terminal) or prints it when `final` (log); at most every 100 ms unless final.
  void update(const std::string& text, bool final = false);
  void finish();  // ends the in-place line
  bool is_terminal() const { return tty_; }

 private:
  bool tty_;
  double last_ = 0;
  size_t last_len_ = 0;
};

std::string progress_bar(double fraction, int width = 24);
std::string format_duration(double seconds);  // "1:23" or "1:02:03"

}  // namespace omniloc::cli
