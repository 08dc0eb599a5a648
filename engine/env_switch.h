// A boolean switch read from the environment once, for the kernels' A/B toggles (OMNILOC_WINOGRAD=0,
// OMNILOC_LINEAR_INT8=1, ...): `fallback` unless `name` is set to 0, off or false (then false) or to 1, on or true
// (then true); any other value leaves the fallback.
#pragma once

namespace omniloc {

bool env_switch(const char* name, bool fallback);

}  // namespace omniloc
