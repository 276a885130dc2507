#!/usr/bin/env bash
# Fuzzes the config reader and the snapshot reader with libFuzzer (clang 14,
# ASan + UBSan): at least RUNS inputs each (default 100000), seeded with the
# shipped configs and with snapshots a tiny run writes; the two run side by
# side. A crash, hang, leak or sanitizer report stops the fuzzer and this
# script with a non-zero status; the input that caused it is left in
# build/fuzz/findings/. About 5 minutes on 2 cores at the default.
# The seed snapshots are written by a glacier_sph built here under the
# sanitizers, or by the one GLACIER_SEED_APP names (scripts/test.sh passes
# the Release build's, which saves compiling the application a third time).
#   scripts/fuzz.sh [RUNS]
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-100000}
cmake --preset fuzz > /dev/null
if [ -n "${GLACIER_SEED_APP:-}" ]; then
  cmake --build --preset fuzz --target fuzz_config fuzz_snapshot
  seed_app=$GLACIER_SEED_APP
else
  cmake --build --preset fuzz --target fuzz_config fuzz_snapshot glacier_sph
  seed_app=build/fuzz/glacier_sph
fi
work=build/fuzz/work
findings=build/fuzz/findings
rm -rf "$work"
mkdir -p "$work/seed_config" "$work/seed_snapshot" "$work/corpus_config" "$work/corpus_snapshot" \
  "$findings"
cp configs/*.ini "$work/seed_config/"
# A seed with command-line overrides after "--".
{ cat configs/film.ini; printf '\n--\ntime.end=0.1\ncorrection.tolerance=1e-4\n'; } \
  > "$work/seed_config/film_overrides.ini"
# Snapshots with and without particles, with a restart group, from a tiny column.
ASAN_OPTIONS=detect_leaks=0 "$seed_app" configs/column.ini --quiet \
  --set scene.width=2 --set scene.layers=2 --set scene.wall_layers=2 --set time.end=0.1 \
  --set output.interval=0.05 --set "output.dir=$work/run" > /dev/null
cp "$work"/run/snapshot_*.h5 "$work/seed_snapshot/"
export LSAN_OPTIONS="suppressions=$PWD/fuzz/lsan.supp:print_suppressions=0"
opts=(-runs="$runs" -timeout=10 -rss_limit_mb=2048 -max_len=65536 -print_final_stats=1
      -artifact_prefix="$findings/")
# Both targets at once (one core each); each log is printed when it ends.
pids=()
for target in config snapshot; do
  build/fuzz/fuzz_$target "${opts[@]}" "$work/corpus_$target" "$work/seed_$target" \
    > "$work/fuzz_$target.log" 2>&1 &
  pids+=($!)
done
failed=0
for k in 0 1; do
  target=$([ $k -eq 0 ] && echo config || echo snapshot)
  if wait "${pids[$k]}"; then status=0; else status=$?; fi
  echo "fuzz.sh: fuzz_$target, $runs inputs:"
  grep -E "^(Done|stat::|SUMMARY|==[0-9]+==ERROR)" "$work/fuzz_$target.log" || true
  if [ "$status" -ne 0 ]; then
    tail -n 40 "$work/fuzz_$target.log"
    echo "fuzz.sh: fuzz_$target found a problem (status $status); the input is in $findings/"
    failed=1
  fi
done
[ "$failed" -eq 0 ] || exit 1
echo "fuzz.sh: no crash, hang, leak or sanitizer report in $runs inputs each"
