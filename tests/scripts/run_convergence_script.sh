#!/usr/bin/env bash
# scripts/convergence.py --quick runs and writes what it promises: the CSV, the
# plot and the section of a stability page between its markers; and the
# observed order in dt of the film's start-up is 1 (backward Euler).
#   run_convergence_script.sh GLACIER_SPH SOURCE_DIR
# Exits 77 (CTest: skipped) when there is no .venv with matplotlib.
set -euo pipefail
app=$1 src=$2
py="$src/.venv/bin/python"
if [ ! -x "$py" ] || ! "$py" -c "import matplotlib" 2>/dev/null; then
  echo "SKIP convergence.py: no $src/.venv with matplotlib"
  exit 77
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
printf '# page\n\n<!-- convergence:begin -->\nold\n<!-- convergence:end -->\n\ntail\n' > "$work/stability.md"
"$py" "$src/scripts/convergence.py" --exe "$app" --quick --csv "$work/conv.csv" \
  --img "$work/conv.png" --doc "$work/stability.md"
test -s "$work/conv.png"
grep -q "observed order" "$work/stability.md"
grep -q "^tail$" "$work/stability.md"
! grep -q "^old$" "$work/stability.md"
"$py" - "$work/conv.csv" <<'PY'
import csv, math, sys
rows = list(csv.DictReader(open(sys.argv[1])))
res = [r for r in rows if r["study"] == "resolution"]
dt = [r for r in rows if r["study"] == "time_step"]
assert len(res) == 2 and len(dt) == 3, (len(res), len(dt))
for r in res:
    assert 0 < float(r["error_analytic"]) < 0.02, r   # the film within 2% at steady state
d0, d1 = float(dt[0]["change_to_half_dt"]), float(dt[1]["change_to_half_dt"])
order = math.log(d0 / d1) / math.log(2)
assert 0.8 < order < 1.2, f"observed order in dt {order}, expected 1"
print(f"convergence.py: complete; order in dt {order:.2f}")
PY
