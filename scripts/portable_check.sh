#!/usr/bin/env bash
# The build for the machine's own instructions (GLACIER_NATIVE, the default)
# and a portable one (-DGLACIER_NATIVE=OFF) give the same results to the bit:
# the core rounds every expression as written (-ffp-contract=off; docs/
# performance.md, The build machine's instruction set). Builds the portable
# executable in build/portable, runs three short scenes with both, and
# compares their diagnostics column by column, the wall-time column aside.
#   scripts/portable_check.sh [NATIVE_APP]   # default build/release/glacier_sph
set -euo pipefail
cd "$(dirname "$0")/.."
native=${1:-build/release/glacier_sph}
[ -x "$native" ] || { echo "portable_check.sh: $native not built" >&2; exit 2; }
cmake -S . -B build/portable -G Ninja -DCMAKE_BUILD_TYPE=Release -DGLACIER_NATIVE=OFF \
  -DGLACIER_WERROR=ON -DGLACIER_BUILD_TESTS=OFF -DGLACIER_BUILD_BENCH=OFF > /dev/null
cmake --build build/portable --target glacier_sph
portable=build/portable/glacier_sph
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The dam break (linearized correction, kept lists), the film with the
# implicit viscosity (conjugate gradient, periodic), the obstacle slope in the
# paper's literal regime (clusters, inflow) and as a glacier, shortened so that
# the ice meets the pillar (bodies, friction, yield, members moving alone).
scenes=(
  "dam configs/dam_break_coarse.ini --set time.end=0.3"
  "film configs/film.ini --set viscosity.method=implicit --set time.end=20"
  "slope configs/obstacle_slope_balance.ini --set time.end=150"
  "glacier configs/obstacle_slope.ini --set time.end=20 --set slope.length=30 --set pillar.x=14"
)
status=0
for s in "${scenes[@]}"; do
  read -r name args <<< "$s"
  for build in native portable; do
    app=$native
    [ "$build" = portable ] && app=$portable
    # shellcheck disable=SC2086
    "$app" $args --threads 2 --overwrite --set output.snapshots=false \
      --set "output.dir=$work/$name-$build" > "$work/$name-$build.log" 2>&1
    csv=$work/$name-$build/diagnostics.csv
    col=$(head -1 "$csv" | tr , '\n' | grep -n -x wall_seconds | cut -d: -f1)
    cut -d, --complement -f"$col" "$csv" > "$work/$name-$build.csv"
  done
  rows=$(($(wc -l < "$work/$name-native.csv") - 1))
  if cmp -s "$work/$name-native.csv" "$work/$name-portable.csv"; then
    echo "portable_check.sh: $name: $rows diagnostics rows equal"
  else
    echo "portable_check.sh: $name: the native and portable builds differ:" >&2
    diff "$work/$name-native.csv" "$work/$name-portable.csv" | head -n 6 >&2 || true
    status=1
  fi
done
exit $status
