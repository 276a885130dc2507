#!/usr/bin/env bash
# scripts/film_resolution.py --quick and scripts/column_resolution.py --from-csv run and write
# what they promise: the CSV (the film), the plots and the sections of a validation page between
# their markers, every other line of the page kept.
#   run_resolution_scripts.sh GLACIER_SPH SOURCE_DIR
# Exits 77 (CTest: skipped) when there is no .venv with matplotlib.
set -euo pipefail
app=$1 src=$2
py="$src/.venv/bin/python"
if [ ! -x "$py" ] || ! "$py" -c "import matplotlib" 2>/dev/null; then
  echo "SKIP resolution scripts: no $src/.venv with matplotlib"
  exit 77
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
printf '# page\n\n<!-- film-resolution:begin -->\nold\n<!-- film-resolution:end -->\n\nmiddle\n\n<!-- column-resolution:begin -->\nold\n<!-- column-resolution:end -->\n\ntail\n' \
  > "$work/validation.md"
"$py" "$src/scripts/film_resolution.py" --exe "$app" --quick --csv "$work/film.csv" \
  --img "$work/film.png" --doc "$work/validation.md"
"$py" "$src/scripts/column_resolution.py" --from-csv --csv "$src/docs/data/column_resolution.csv" \
  --img "$work/column.png" --doc "$work/validation.md"
test -s "$work/film.png"
test -s "$work/column.png"
grep -q "^| consistent | extrapolated | 1e-6 | 15 |" "$work/validation.md"
grep -q "^| at rest | 2 | 16 × 40 |" "$work/validation.md"
grep -q "^middle$" "$work/validation.md"
grep -q "^tail$" "$work/validation.md"
! grep -q "^old$" "$work/validation.md"
"$py" - "$work/film.csv" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
assert len(rows) == 4, len(rows)
assert {r["setting"] for r in rows} == {"shipped", "consistent"}, rows
for r in rows:
    assert 0 < float(r["relative_l2"]) < 0.2, r
print("resolution scripts: complete")
PY
