#!/usr/bin/env bash
# The README's test command: installs what is missing, builds, and runs every test.
#   scripts/test.sh              Release build in build/
#   scripts/test.sh --sanitize   ASan + UBSan build in build-sanitize/ (the build ~30 min, the tests 8-46 min on 2 cores: see README)
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
"$here/scripts/install_deps.sh" --test
extra=()
if [[ "${1:-}" == "--sanitize" ]]; then
  export BUILD_DIR=${BUILD_DIR:-$here/build-sanitize} BUILD_TYPE=RelWithDebInfo
  export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
  extra+=(-DOMNILOC_SANITIZE=ON -DOMNILOC_BUILD_BENCH=OFF)
fi
build=${BUILD_DIR:-$here/build}
# CTest runs two test programs at once on two cores, each with two OpenMP threads: spinning waiters would
# steal the core their partner needs, so waiting threads sleep at once (results do not depend on it).
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
BUILD_DIR=$build "$here/scripts/build.sh" "${extra[@]}"
cd "$build"
ctest --output-on-failure -j"$(nproc)" --timeout 1200
