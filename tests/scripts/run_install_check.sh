#!/usr/bin/env bash
# Installs the build into a fresh prefix, then configures, builds and runs a
# project outside the tree (tests/install) against it with find_package(glacier).
#   run_install_check.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1 src=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cmake --install "$build" --prefix "$work/prefix" > "$work/install.log"
test -f "$work/prefix/include/glacier/core/kernel.hpp"
test -f "$work/prefix/lib/cmake/glacier/glacierConfig.cmake" ||
  test -f "$work/prefix/lib/x86_64-linux-gnu/cmake/glacier/glacierConfig.cmake"
cmake -S "$src/tests/install" -B "$work/consumer" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$work/prefix" > "$work/configure.log" || { cat "$work/configure.log"; exit 1; }
cmake --build "$work/consumer" > "$work/build.log" || { cat "$work/build.log"; exit 1; }
"$work/consumer/consumer"
