// Thread count for every parallel kernel. Set by --threads on the CLI, else OMNILOC_NUM_THREADS, else
// OMP_NUM_THREADS, else the number of cores.
#pragma once

#include <cstdint>

namespace omniloc {

int num_threads();
void set_num_threads(int n);

// RAII: run a scope with another thread count.
class ScopedNumThreads {
 public:
  explicit ScopedNumThreads(int n) : previous_(num_threads()) { set_num_threads(n); }
  ~ScopedNumThreads() { set_num_threads(previous_); }

 private:
  int previous_;
};

}  // namespace omniloc
