#include "engine/env_switch.h"

#include <cstdlib>
#include <cstring>
#include <initializer_list>

namespace omniloc {

bool env_switch(const char* name, bool fallback) {
  const char* v = std::getenv(name);
  if (!v) return fallback;
  for (const char* off : {"0", "off", "false"})
    if (std::strcmp(v, off) == 0) return false;
  for (const char* on : {"1", "on", "true"})
    if (std::strcmp(v, on) == 0) return true;
  return fallback;
}

}  // namespace omniloc
