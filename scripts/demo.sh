#!/usr/bin/env bash
# The README's first command: installs what is missing, builds, and runs the main job (omniloc demo) on the
# built-in synthetic building. Output goes to ./omniloc-demo/ unless OUT is set.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
"$here/scripts/install_deps.sh"
"$here/scripts/build.sh"
"${BUILD_DIR:-$here/build}/bin/omniloc" demo --out "${OUT:-$PWD/omniloc-demo}" "$@"
