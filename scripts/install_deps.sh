#!/usr/bin/env bash
# Installs what omniloc needs from Debian 12's packages (as root, or with sudo). --test adds the test oracle
# (PyTorch, torchvision) and the tools the tests use (headless Chromium renders the HTML report).
set -euo pipefail
build_pkgs=(build-essential cmake libeigen3-dev nlohmann-json3-dev libstb-dev libgtest-dev libbenchmark-dev)
test_pkgs=(python3-torch python3-torchvision python3-numpy chromium)
pkgs=("${build_pkgs[@]}")
[[ "${1:-}" == "--test" ]] && pkgs+=("${test_pkgs[@]}")
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "installing: ${missing[*]}"
  SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
