#!/usr/bin/env bash
# Installs the dependencies, builds Release and runs the main job.
# Extra arguments go to glacier_sph.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
cmake --preset release
cmake --build --preset release
# --overwrite: running the quick start again replaces its own earlier output.
./build/release/glacier_sph configs/obstacle_slope.ini --overwrite "$@"
