// The measurements the `omniloc bench` modes share (tools/cli_bench_*.cpp): clocks, the median, peak RSS.
#pragma once

#include <vector>

namespace omniloc::cli {

double wall_seconds();  // steady clock
double cpu_seconds();   // this process's CPU time, all threads
double median_of(std::vector<double> v);  // the middle value (mean of the middle two for an even count); v non-empty
// Peak resident set size of this process in MiB, from /proc/self/status (VmHWM, in kB); -1 if unreadable.
double peak_rss_mib();

}  // namespace omniloc::cli
