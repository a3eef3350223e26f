#!/usr/bin/env bash
# Set up huskyloc on a fresh Debian machine with Python 3.11: system packages (Mesa, for
# MuJoCo's offscreen rendering), then a virtual environment in .venv with the extras asked for.
#   tools/install.sh            robot side + simulator (run capture in the simulated world)
#   tools/install.sh all        + training (torch, torchvision, onnx), plotting and dev tools
set -euo pipefail
cd "$(dirname "$0")/.."
what="${1:-sim}"
apt_packages=(libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 systemd)
missing=()
for p in "${apt_packages[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then sudo=""; else sudo="sudo"; fi
  echo "install.sh: apt-get install ${missing[*]}" >&2
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
[ -x .venv/bin/python ] || python3 -m venv .venv
case "$what" in
  sim) extras="sim" ;;
  all) extras="sim,train,plot,dev" ;;
  *) echo "usage: tools/install.sh [sim|all]" >&2; exit 2 ;;
esac
# torch/torchvision are pinned to the builds this project is tested with
torch_pins=()
[ "$what" = all ] && torch_pins=("torch==2.14.1" "torchvision==0.29.1")
.venv/bin/python -m pip install -q --upgrade pip >/dev/null
.venv/bin/python -m pip install -q -e ".[${extras}]" "${torch_pins[@]}"
echo "install.sh: ready (.venv, extras: ${extras})" >&2
