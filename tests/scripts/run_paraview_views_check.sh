#!/usr/bin/env bash
# Runs a short obstacle-slope scene (as run_seed_scripts.sh does) and renders its
# views with scripts/paraview_views.py in ParaView; checks that every PNG is
# there, has the size asked for and is no blank image (the top view shows fluid
# dark blue and coloured clusters), and that bad requests are refused clearly.
#   run_paraview_views_check.sh GLACIER_SPH SOURCE_DIR
# Exits 77 (CTest: skipped) when pvpython is not installed, or there is no
# display and no Xvfb.
set -euo pipefail
app=$1 src=$2
if ! command -v pvpython > /dev/null; then
  echo "SKIP: pvpython not found (Debian: apt-get install paraview python3-paraview xvfb)"
  exit 77
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# A display: a virtual one (Xvfb) where there is none.
. "$src/tests/scripts/virtual_display.sh"
start_virtual_display "$work"
# The seed scene, short (run_seed_scripts.sh's): snapshots at t = 0, 200, 400.
# One thread: on a loaded machine OpenMP's waiting threads would slow it down.
out="$work/slope run"
"$app" "$src/configs/obstacle_slope_balance.ini" --quiet --threads 1 --set "output.dir=$out" \
  --set time.end=400 --set slope.length=30 --set pillar.x=14 --set output.interval=200 \
  > "$work/log" 2>&1 || { cat "$work/log"; exit 1; }
views="$src/scripts/paraview_views.py"
png="$work/png"
# t = 200 and 400 at a given size; the last step (the default) at the width
# alone, each view's height from its aspect.
pvpython "$views" "$out/snapshot.xmf" --time 200 --time 400 -o "$png" --size 640 360 \
  > "$work/written" 2> "$work/stderr" || { cat "$work/written" "$work/stderr"; exit 1; }
cat "$work/written" "$work/stderr"
# The slope angle and spacing come from the run's config.ini, not a fallback.
if grep -q "warning" "$work/stderr"; then echo "paraview_views.py fell back: $(cat "$work/stderr")"; exit 1; fi
pvpython "$views" "$out/snapshot.xmf" -o "$work/png_aspect" --size 800 > "$work/written_aspect"
cat "$work/written_aspect"
test "$(wc -l < "$work/written")" -eq 6 || { echo "expected 6 images written"; exit 1; }
test "$(wc -l < "$work/written_aspect")" -eq 3 || { echo "expected 3 images written"; exit 1; }
pvpython - "$png" "$work/png_aspect" <<'PY'
import os, sys
import numpy as np
from vtk.numpy_interface import dataset_adapter as dsa
from vtkmodules.vtkIOImage import vtkPNGReader

def image(path):
    if not os.path.isfile(path) or os.path.getsize(path) == 0:
        sys.exit(f"{path}: missing")
    r = vtkPNGReader()
    r.SetFileName(path)
    r.Update()
    img = r.GetOutput()
    w, h, _ = img.GetDimensions()
    rgb = np.asarray(dsa.WrapDataObject(img).PointData[0])[:, :3].astype(int)
    return w, h, rgb

for t in ("t000200", "t000400"):
    for v in ("top", "bed", "side"):
        path = os.path.join(sys.argv[1], f"{t}_{v}.png")
        w, h, rgb = image(path)
        if (w, h) != (640, 360):
            sys.exit(f"{path}: {w} x {h}, not 640 x 360")
        colours = len(np.unique(rgb[:, 0] * 65536 + rgb[:, 1] * 256 + rgb[:, 2]))
        white = np.all(rgb > 250, axis=1).mean()
        if colours < 20 or white > 0.97:
            sys.exit(f"{path}: blank ({colours} colours, {white:.0%} white)")
        print(f"{path}: {w} x {h}, {colours} colours, {white:.0%} white")
    # The top view: cluster ice in colours that are neither blue nor grey nor
    # the pale bed; at t = 400, where the ice has met the pillar, fluid ice
    # dark blue (0.05, 0.1, 0.45) too (at t = 200 the ice is one cluster).
    _, _, rgb = image(os.path.join(sys.argv[1], f"{t}_top.png"))
    r, g, b = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    dark_blue = (b > 60) & (b > 2 * r + 20) & (b > 2 * g + 10) & (r < 60)
    vivid = (np.max(rgb, axis=1) - np.min(rgb, axis=1) > 80) & ~(b > r + 40)
    print(f"{t} top view: {dark_blue.sum()} dark-blue pixels, {vivid.sum()} coloured")
    if t == "t000400" and dark_blue.sum() < 20:
        sys.exit(f"{t}: the top view shows no fluid ice (dark blue)")
    if vivid.sum() < 1000:
        sys.exit(f"{t}: the top view shows no cluster ice (colours)")
# At the width alone, each view is as high as its aspect makes it: the top
# view about (bed width 26 / length 33) x 800, the side view higher (the pillar).
sizes = {v: image(os.path.join(sys.argv[2], f"t000400_{v}.png"))[:2]
         for v in ("top", "bed", "side")}
print("at width 800:", sizes)
for v, (w, h) in sizes.items():
    if w != 800:
        sys.exit(f"{v}: {w} wide, not 800")
if not 560 < sizes["top"][1] < 700:
    sys.exit(f"top view {sizes['top']}: not framed on the bed")
print("images: ok")
PY
# Clear refusals: a time not in the series, a missing file, a series without
# kind and cluster_id.
expect_error() {
  local what=$1; shift
  if pvpython "$views" "$@" -o "$work/bad" > /dev/null 2> "$work/err"; then
    echo "paraview_views.py accepted $*"; exit 1
  fi
  grep -q "$what" "$work/err" || { cat "$work/err"; echo "expected: $what"; exit 1; }
  cat "$work/err"
}
expect_error "t = 300 is not in the series" "$out/snapshot.xmf" --time 300
expect_error "no such file" "$work/none.xmf"
slim="$work/slim"
"$app" "$src/configs/obstacle_slope_balance.ini" --quiet --threads 1 --set "output.dir=$slim" \
  --set time.end=1 --set slope.length=30 --set pillar.x=14 \
  --set output.fields=position,velocity > "$work/log" 2>&1 \
  || { cat "$work/log"; exit 1; }
expect_error "output.fields left them out" "$slim/snapshot.xmf"
test ! -e "$work/bad" || { echo "a refused request wrote images"; exit 1; }
echo "paraview views: ok"
