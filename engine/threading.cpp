#include "engine/threading.h"

#include <omp.h>

#include <cstdlib>
#include <string>

namespace omniloc {

namespace {
int initial_threads() {
  for (const char* var : {"OMNILOC_NUM_THREADS", "OMP_NUM_THREADS"}) {
    if (const char* v = std::getenv(var)) {
      const int n = std::atoi(v);
      if (n > 0) return n;
    }
  }
  return omp_get_num_procs();
}
int& thread_count() {
  static int n = [] {
    const int t = initial_threads();
    omp_set_num_threads(t);
    return t;
  }();
  return n;
}
}  // namespace

int num_threads() { return thread_count(); }

void set_num_threads(int n) {
  if (n < 1) n = 1;
  thread_count() = n;
  omp_set_num_threads(n);
}

}  // namespace omniloc
