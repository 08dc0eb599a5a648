#!/bin/sh
# omniloc vs PyTorch only: bench/compare (which supersedes the old PyTorch-only comparison) without the ONNX
# Runtime column. Extra arguments go to it (e.g. --markdown, --runs 5, --archs alexnet,mobilenet_v3_large).
set -eu
here=$(cd "$(dirname "$0")" && pwd)
exec "$here/compare" --peers pytorch,omniloc "$@"
