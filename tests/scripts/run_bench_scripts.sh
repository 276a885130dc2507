#!/usr/bin/env bash
# The speed tools run and write what they promise: glacier_bench (scene and
# neighbors, 1 and 2 threads, CSV rows with every column), the reference
# code's scenes from scripts/reference_compare.py, and scripts/tradeoff.py on
# one quick sweep of the column (markdown, CSV, plot).
#   run_bench_scripts.sh GLACIER_BENCH GLACIER_SPH SOURCE_DIR
# The tradeoff part exits 77 (CTest: skipped) when there is no .venv with
# matplotlib; glacier_bench is checked first either way.
set -euo pipefail
bench=$1 app=$2 src=$3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$bench" scene "$src/configs/dam_break_coarse.ini" --steps 3 --repeats 2 --threads 1 2 \
  --csv "$work/scene.csv" > "$work/scene.txt"
cat "$work/scene.txt"
grep -q "speedup 2 threads over 1" "$work/scene.txt"
"$bench" neighbors --particles 4000 --neighbours 30 --repeats 2 --threads 1 2 \
  --csv "$work/nb.csv" > "$work/nb.txt"
cat "$work/nb.txt"
python3 - "$work/scene.csv" "$work/nb.csv" <<'PY'
import csv, sys
scene = list(csv.DictReader(open(sys.argv[1])))
assert len(scene) == 4, f"expected 2 repeats x 2 thread counts, got {len(scene)} rows"
for r in scene:
    for key in ("wall_s", "fluid_particle_steps_per_s", "grid_ms", "correction_ms",
                "correction_ms_per_iteration", "output_ms_per_snapshot", "rss_bytes_per_particle"):
        assert float(r[key]) > 0, (key, r[key])
    assert int(float(r["steps"])) == 3 and int(float(r["fluid"])) == 6859
# The same arithmetic with 1 and 2 threads: identical iterations and errors.
for a, b in zip(scene[0::2], scene[1::2]):
    assert a["iterations_per_step"] == b["iterations_per_step"]
    assert a["max_density_error"] == b["max_density_error"]
nb = list(csv.DictReader(open(sys.argv[2])))
assert len(nb) == 4
for r in nb:
    assert 27 < float(r["mean_neighbours"]) < 33, r["mean_neighbours"]
    assert float(r["total_us_per_particle"]) > 0
    # The half list holds each pair once: half the whole list's entries.
    assert abs(2 * float(r["half_entries_per_particle"]) - float(r["mean_neighbours"])) < 1e-6, r
    assert float(r["half_total_us_per_particle"]) > 0
print("glacier_bench: CSV rows complete")
PY
# The reference code's scenes (scripts/reference_compare.py; the reference
# itself is not installed here): the dam break of configs/dam_break.ini and
# the search's 64 000-particle lattice.
python3 "$src/scripts/reference_compare.py" --write-scenes "$work/ref" > /dev/null
python3 - "$work/ref" <<'PY'
import json, sys
d = json.load(open(sys.argv[1] + "/dam.json"))
c = d["Configuration"]
assert c["particleRadius"] == 0.0125 and c["DFSPH"]["maxError"] == 0.05, c
assert c["boundaryHandlingMethod"] == 0 and c["simulationMethod"] == 4, c
assert d["Materials"][0]["Standard viscosity"]["viscosity"] == 0.01
b = d["FluidBlocks"][0]
size = [e - s for s, e in zip(b["start"], b["end"])]
assert all(abs(x - 1) < 1e-12 for x in size), size
tank = d["RigidBodies"][0]
lo = [t - s / 2 for t, s in zip(tank["translation"], tank["scale"])]
hi = [t + s / 2 for t, s in zip(tank["translation"], tank["scale"])]
assert sorted(tank["scale"]) == [1.5, 3, 4] and lo[1] == 0, tank
assert all(l < s and e < h for l, s, e, h in zip(lo, b["start"], b["end"], hi)), (lo, hi, b)
s = json.load(open(sys.argv[1] + "/search.json"))
b = s["FluidBlocks"][0]
assert s["Configuration"]["particleRadius"] == 0.0125 and not s.get("RigidBodies")
assert all(abs((e - st) / 0.025 - 41) < 1e-6 for st, e in zip(b["start"], b["end"])), b
print("reference_compare.py: scenes as configs/dam_break.ini")
PY
py="$src/.venv/bin/python"
if [ ! -x "$py" ] || ! "$py" -c "import matplotlib" 2>/dev/null; then
  echo "SKIP tradeoff.py: no $src/.venv with matplotlib"
  exit 77
fi
"$py" "$src/scripts/tradeoff.py" --app "$app" --quick --only column --threads 1 \
  --markdown "$work/tradeoff.md" --img "$work/img" --csv "$work/tradeoff.csv"
test -s "$work/img/column.png"
grep -q "Pareto" "$work/tradeoff.md"
# The page names the executable's revision and the machine it was made on.
grep -Eq '^Made by glacier_sph .*\(.+\) on [0-9]+ cores \(.+\), [0-9]{4}-[0-9]{2}-[0-9]{2}\.$' \
  "$work/tradeoff.md"
"$py" - "$work/tradeoff.csv" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
sweeps = {r["sweep"] for r in rows}
assert {"tolerance", "cap", "method", "cfl (adaptive)", "preset"} <= sweeps, sweeps
assert all(r["failed"] == "" for r in rows), [r for r in rows if r["failed"]]
assert any(r["pareto"] == "1" for r in rows)
print("tradeoff.py: quick column sweep complete")
PY
