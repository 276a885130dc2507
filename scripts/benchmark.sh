#!/usr/bin/env bash
# The speed benchmark of docs/performance.md: the neighbour search alone, then
# the dam break at spacing 0.05 m and 0.025 m, each with 1 and 2 threads
# measured side by side in every repeat. Prints the median tables and writes
# one CSV row per run to docs/data/bench/ (or to $BENCH_OUT).
#
#   scripts/benchmark.sh            # everything: 25-35 min on 2 cores
#   FINE_END=0.2 scripts/benchmark.sh   # the fine dam break to t = 0.2 s only
#   REPEATS=5 scripts/benchmark.sh
#   MATCHED_CFL=0 scripts/benchmark.sh  # skip the run at the reference's step count
set -euo pipefail
cd "$(dirname "$0")/.."
out=${BENCH_OUT:-docs/data/bench}
repeats=${REPEATS:-3}
threads=${THREADS:-"1 2"}
mkdir -p "$out"
if [ ! -x build/release/glacier_bench ]; then
  cmake --preset release
  cmake --build --preset release --target glacier_bench
fi
bench=build/release/glacier_bench
# shellcheck disable=SC2206
targs=(--threads $threads)
echo "== machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
echo "== revision $(git rev-parse --short=12 HEAD 2>/dev/null || echo unknown), $(date -u +%F)"
echo
echo "== neighbour search, 64 000 particles, ~30 neighbours"
"$bench" neighbors --particles 64000 --neighbours 30 --repeats $((repeats + 2)) "${targs[@]}" \
  --csv "$out/neighbors.csv"
echo
echo "== dam break, spacing 0.05 m (6 859 fluid particles), to t = 1 s"
"$bench" scene configs/dam_break_coarse.ini --repeats "$repeats" "${targs[@]}" \
  --csv "$out/dam_break_coarse.csv"
echo
echo "== dam break, spacing 0.025 m (59 319 fluid particles), to t = ${FINE_END:-1} s"
"$bench" scene configs/dam_break.ini --end "${FINE_END:-1}" --repeats "$repeats" "${targs[@]}" \
  --csv "$out/dam_break.csv"
echo
# The reference code takes 473 steps to t = 1 s; particle-steps per second
# depend on the step (a smaller one needs fewer correction iterations), so the
# fine dam break is also run at the CFL number that takes about as many steps
# (460 at 0.265), on 2 threads only.
matched=${MATCHED_CFL:-0.265}
if [ "$matched" != 0 ]; then
  echo "== dam break, spacing 0.025 m, CFL $matched (about the reference's 473 steps), to t = ${FINE_END:-1} s"
  "$bench" scene configs/dam_break.ini --end "${FINE_END:-1}" --set "time.cfl=$matched" \
    --repeats "$repeats" --threads 2 --csv "$out/dam_break_matched_steps.csv"
  echo
fi
echo "benchmark.sh: CSVs in $out"
