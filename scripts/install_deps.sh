#!/usr/bin/env bash
# Installs the Debian 12 / Ubuntu packages glacier_sph builds, tests and runs
# with (clang 14 and LLVM OpenMP only for the sanitizer, fuzz and ThreadSanitizer
# builds). `--test` adds what only the test suite needs: ParaView with its
# Python (the suite opens the output with ParaView's reader), xvfb (it
# renders an image off-screen) and x11-utils (xdpyinfo: the virtual display answers).
# Idempotent; uses sudo when not run as root.
set -euo pipefail
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
PACKAGES=(
  build-essential cmake ninja-build
  libeigen3-dev libhdf5-dev libcli11-dev catch2
  python3 python3-venv
  clang-14 libclang-rt-14-dev libomp-14-dev
)
if [ "${1:-}" = "--test" ]; then PACKAGES+=(paraview python3-paraview xvfb x11-utils); fi
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install_deps: all packages present"
  exit 0
fi
echo "install_deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq "${missing[@]}"
