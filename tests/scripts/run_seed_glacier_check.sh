#!/usr/bin/env bash
# The seed scene in the glacier regime, reduced: the shipped config
# (configs/obstacle_slope.ini) on a bed 70 long (the full width, 26) with the
# pillar at x = 24, to t = 240. scripts/seed_observations.py measures the six observations from its
# snapshots, and each is asserted against its threshold, so that the physics
# cannot get worse unseen. The thresholds and the full run's numbers:
# docs/seed_scene.md, "The reduced scene in CI".
#   run_seed_glacier_check.sh GLACIER_SPH SOURCE_DIR
# Exits 77 (CTest: skipped) when there is no .venv with the script requirements.
set -euo pipefail
app=$1 src=$2
py="$src/.venv/bin/python"
if [ ! -x "$py" ] || ! "$py" -c "import h5py, numpy" 2>/dev/null; then
  echo "SKIP: no $src/.venv with h5py (python3 -m venv .venv && .venv/bin/pip install -r requirements.txt)"
  exit 77
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
out="$work/glacier"
"$app" "$src/configs/obstacle_slope.ini" --quiet --set "output.dir=$out" \
  --set time.end=240 --set slope.length=70 --set pillar.x=24 \
  > "$work/log" 2>&1 || { cat "$work/log"; exit 1; }
# The speed band 8-20 spacings upstream of the pillar's face (as the full run's
# [10, 40) lies upstream of its pillar); the views at t = 160 and 240, the ice
# tracked from t = 200 (at U it needs about 40 time units to reach the band
# 20-40 spacings past the pillar).
"$py" "$src/scripts/seed_observations.py" "$out" --x 2,14 --steady-from 100 \
  --grounded-from 20 --times 160,240 --track-from 200 --json "$work/obs.json" | tee "$work/obs.md"
"$py" - "$work/obs.json" "$out/diagnostics.csv" <<'PY'
import csv, json, sys
doc = json.load(open(sys.argv[1]))
o = {r["n"]: r for r in doc["observations"]}
fails = []
def need(ok, what):
    print(("ok:   " if ok else "FAIL: ") + what)
    if not ok:
        fails.append(what)
r = o[1]
need(r["snapshots"] >= 7 and 0.75 <= r["speed_min"] and r["speed_max"] <= 1.25,
     f"1 speed {r['speed_min']:.3f}-{r['speed_max']:.3f} U within 0.75-1.25 at "
     f"{r['snapshots']} snapshots")
r = o[2]
need(r["froude_max"] < 0.5, f"2 Froude {r['froude_max']:.3f} < 0.5")
need(r["highest_h"] <= 2.0, f"2 highest ice {r['highest_h']:.2f} H <= 2 H")
r = o[3]
need(r["broken"] >= 0.5, f"3 break-up {r['broken']:.3f} >= 0.5")
# The lee: the paper's fill, 0.8 (the reduced runs reach 0.85-0.88; a pillar
# that leaves a cavity, 0.27 in the regime without friction, and the rigid
# iterations capped at 10, 0.70-0.71, fail it).
r = o[4]
need(min(r["lee"]) >= 0.8, f"4 lee {r['lee'][0]:.3f} / {r['lee'][1]:.3f} >= 0.8")
r = o[5]
need(r["largest_share"] >= 0.6 and r["fluid"] <= 0.2,
     f"5 largest cluster {r['largest_share']:.3f} >= 0.6, fluid {r['fluid']:.3f} <= 0.2")
need(r["tracked"] >= 50 and r["arrived"] >= 0.25 * r["tracked"] and r["in_large"] >= 0.5,
     f"5 tracked {r['tracked']}, {r['arrived']} arrived, {r['in_large']:.3f} in large clusters")
r = o[6]
need(r["cover"] >= 0.5 and r["near"] >= 2 * r["elsewhere"],
     f"6 bed cover {r['cover']:.2f}, fluid {r['near']:.3f} >= 2 x {r['elsewhere']:.3f}")
# The fed ice joins the body it feeds (clusters.yield_body_size).
need(doc["inlet_fluid_max"] is not None and doc["inlet_fluid_max"] <= 0.05,
     f"inlet fluid fraction {doc['inlet_fluid_max']} <= 0.05")
# The run's health: no correction at its cap, no kick.
rows = list(csv.DictReader(open(sys.argv[2])))
capped = sum(1 for x in rows if int(x["iterations"]) >= 100)  # correction.max_iterations
vmax = max(float(x["max_speed"]) for x in rows)
need(capped == 0, f"{capped} steps with the correction at its cap")
need(vmax < 5.0, f"peak speed {vmax:.2f} U < 5 U")
sys.exit(1 if fails else 0)
PY
# scripts/seed_robustness.py on a batch folder of two runs (the same one twice):
# its table has the six observations, each holding in both, and --require
# passes; with the first view at t = 20, before the ice has filled the
# pillar's lee, the lee holds in neither and --require fails it.
batch="$work/batch"
mkdir -p "$batch"
ln -s "$out" "$batch/000_a"
ln -s "$out" "$batch/001_b"
cat > "$batch/batch.json" <<'JSON'
{"runs": [{"name": "000_a", "vary": {"clusters.epsilon": "0.06"}},
          {"name": "001_b", "vary": {"clusters.epsilon": "0.07"}}]}
JSON
"$py" "$src/scripts/seed_robustness.py" "$batch" --need 2 --require > "$work/rob.md" ||
  { cat "$work/rob.md"; echo "seed_robustness.py --require failed the runs the test passed"; exit 1; }
cat "$work/rob.md"
test "$(grep -c '^| [1-6] .* | 2 of 2 |$' "$work/rob.md")" -eq 6
grep -q '| base | clusters.epsilon = 0.07 |' "$work/rob.md"
grep -q '^each observation holds in at least 2 of 2 runs$' "$work/rob.md"
if "$py" "$src/scripts/seed_robustness.py" "$batch" --need 2 --times 20,240 --require \
    > "$work/rob_early.md"; then
  cat "$work/rob_early.md"; echo "seed_robustness.py --require passed an empty lee"; exit 1
fi
cat "$work/rob_early.md"
grep -q '^| 4 the lee fills .* | 0 of 2 |$' "$work/rob_early.md"
grep -q '^short of 2 of 2: .*4 the lee fills' "$work/rob_early.md"
echo "seed glacier observations: ok"
