#!/usr/bin/env bash
# The Glen slab's error against the analytic profile at 8, 16 and 32 particles
# through the depth (docs/validation.md, "Glen slab"): the diagnostic solve on
# the unsheared lattice (the first step), and the profile after 10 a of steady
# flow, by which the lattice has sheared through several spacings. Prints a
# markdown table: configs/glen_slab.ini and glen_slab_sliding.ini, each
# law, pair mean and resolution, with the observed order between resolutions.
# Usage: scripts/glen_slab_convergence.sh [path/to/glacier_sph]
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
APP="${1:-$ROOT/build/release/glacier_sph}"
OUT="$(mktemp -d)"
trap 'rm -rf "$OUT"' EXIT

# error CONFIG RESOLUTION END [--set ...]: the film's relative L2 error at time END.
error() {
  local cfg="$1" r="$2" end="$3"
  shift 3
  # The periodic box stays 6 particles wide, dt 0.05 a (0.025 a sliding), within
  # the CFL limit at 32 layers.
  local width dt
  width=$(awk -v r="$r" 'BEGIN { printf "%d", 6 / r + 0.5 }')
  dt=$(awk -v r="$r" -v c="$cfg" 'BEGIN { d = (c ~ /sliding/) ? 0.025 : 0.05; printf "%.6g", d * r * r }')
  "$APP" "$ROOT/configs/$cfg" --overwrite --set output.dir="$OUT/run" --set output.snapshots=false \
    --set scene.resolution="$r" --set scene.width="$width" --set time.dt="$dt" \
    --set time.end="$end" "$@" 2>&1 | awk '/film relative L2 error/ { print $5 }'
}

order() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.2f", log(a / b) / log(2) }'; }
pct() { awk -v e="$1" 'BEGIN { printf "%.2f %%", 100 * e }'; }

echo "| case | 8 layers | 16 | 32 | order 8→16 | 16→32 |"
echo "| --- | --- | --- | --- | --- | --- |"
row() {
  local label="$1" cfg="$2" end="$3"
  shift 3
  local e8 e16 e32
  e8=$(error "$cfg" 0.5 "$end" "$@")
  e16=$(error "$cfg" 1 "$end" "$@")
  e32=$(error "$cfg" 2 "$end" "$@")
  echo "| $label | $(pct "$e8") | $(pct "$e16") | $(pct "$e32") | $(order "$e8" "$e16") | $(order "$e16" "$e32") |"
}
one_step=0.01
row "Glen n = 3, no slip, diagnostic (harmonic mean)" glen_slab.ini "$one_step"
row "Glen n = 3, no slip, diagnostic (arithmetic mean)" glen_slab.ini "$one_step" --set rheology.pair_mean=arithmetic
row "Glen n = 3, no slip, after 10 a" glen_slab.ini 10
row "Glen n = 3, linear sliding at 10 m/a, diagnostic" glen_slab_sliding.ini "$one_step"
row "Glen n = 3, linear sliding at 10 m/a, after 10 a" glen_slab_sliding.ini 10
