#!/usr/bin/env bash
# Runs a short obstacle-slope scene (the shipped config with the pillar moved up
# to the initial ice and a shorter bed) and the scripts that remake the paper's
# figures and measures from its snapshots: render_views.py, seed_measures.py,
# make_movie.py. Checks that each wrote what it promises.
#   run_seed_scripts.sh GLACIER_SPH SOURCE_DIR
# Exits 77 (CTest: skipped) when there is no .venv with the script requirements.
set -euo pipefail
app=$1 src=$2
py="$src/.venv/bin/python"
if [ ! -x "$py" ] || ! "$py" -c "import h5py, numpy, matplotlib" 2>/dev/null; then
  echo "SKIP: no $src/.venv with h5py and matplotlib (python3 -m venv .venv && .venv/bin/pip install -r requirements.txt)"
  exit 77
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
out="$work/slope run"
"$app" "$src/configs/obstacle_slope_balance.ini" --quiet --set "output.dir=$out" --set time.end=400 \
  --set slope.length=30 --set pillar.x=14 --set output.interval=200 > "$work/log" 2>&1 \
  || { cat "$work/log"; exit 1; }
ls "$out"/snapshot_00000[0-2].h5 > /dev/null
"$py" "$src/scripts/render_views.py" "$out/snapshot_000002.h5" -o "$work/png"
for v in side top bed; do
  test -s "$work/png/snapshot_000002_$v.png" || { echo "missing $v view"; exit 1; }
done
"$py" "$src/scripts/seed_measures.py" "$out" -o "$work/measures" --times 0,200,400 > "$work/table.md"
cat "$work/table.md"
test -s "$work/measures/seed_measures.png"
"$py" - "$work/measures/seed_measures.csv" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
assert [float(r["time"]) for r in rows] == [0.0, 200.0, 400.0], rows
for r in rows:
    assert int(r["ice"]) > 0, r
    for band in ("upstream", "beside", "downstream", "far_downstream"):
        if int(r[f"{band}_ice"]) == 0:
            continue
        f = float(r[f"{band}_fluid_fraction"])
        assert 0.0 <= f <= 1.0, (band, f)
        assert 0.0 <= float(r[f"{band}_biggest_share"]) <= 1.0, r
# At t = 0 the ice is one block at rest, upstream of the pillar and all fluid
# (clusters form in the first step).
assert int(rows[0]["beside_ice"]) == 0 and int(rows[0]["downstream_ice"]) == 0, rows[0]
print("seed_measures.csv: ok")
PY
grep -q "| 400 | beside |" "$work/table.md"
# The six observations, each against its threshold, from the same snapshots
# (the reduced scene's band and times); the snapshots record the gravity the
# run used (balance gravity: tilted 10 degrees, |g| = 3 nu / (H^2 sin a)).
"$py" "$src/scripts/seed_observations.py" "$out" --x 2,10 --steady-from 200 --grounded-from 100 \
  --times 200,400 > "$work/observations.md"
cat "$work/observations.md"
test "$(grep -c '^| [1-6] ' "$work/observations.md")" -eq 6
grep -q " of 6 hold" "$work/observations.md"
"$py" - "$out/snapshot_000000.h5" <<'PY'
import math, sys
import h5py
g = h5py.File(sys.argv[1], "r").attrs["gravity"]
assert len(g) == 3 and g[2] < 0, g
assert abs(math.degrees(math.atan2(g[0], -g[2])) - 10) < 1e-9, g
nu = 2.0e-9 / 3.17e-6
assert abs(math.hypot(g[0], g[2]) - 3 * nu / (36 * math.sin(math.radians(10)))) < 1e-12, g
print("gravity attribute: ok")
PY
"$py" "$src/scripts/make_movie.py" "$out" -o "$work/movie.gif"
test -s "$work/movie.gif"
# A snapshot of another scene is refused with a clear error, not a traceback.
"$app" "$src/configs/film.ini" --quiet --set "output.dir=$work/film" --set time.end=0.002 \
  > /dev/null 2>&1
if "$py" "$src/scripts/render_views.py" "$work/film/snapshot_000000.h5" -o "$work/png" \
     2> "$work/err"; then
  echo "render_views.py accepted a film snapshot"; exit 1
fi
grep -q "not obstacle_slope" "$work/err"
echo "seed scripts: ok"
