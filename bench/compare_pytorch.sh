#!/bin/sh
# Builds omniloc (Release) if needed and runs bench/compare_pytorch.py: the six backbones at 1x3x128x512 with
# 1 and 2 threads, torchvision and omniloc in the same run. Extra arguments go to the script
# (e.g. --markdown, --runs 5, --archs alexnet,mobilenet_v3_large).
set -eu
here=$(cd "$(dirname "$0")" && pwd)
build=${OMNILOC_BUILD_DIR:-$here/../build}
if [ ! -x "$build/bin/omniloc" ]; then
  cmake -S "$here/.." -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null
  cmake --build "$build" --target omniloc -j"$(nproc)"
fi
exec /usr/bin/python3 "$here/compare_pytorch.py" --omniloc "$build/bin/omniloc" "$@"
