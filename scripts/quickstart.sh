#!/usr/bin/env bash
# Installs the dependencies and the Python environment (.venv), builds Release,
# runs the main job and renders the paper's views of its last snapshot.
# Extra arguments go to glacier_sph.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
scripts/python_env.sh
cmake --preset release
cmake --build --preset release
app=./build/release/glacier_sph
# --overwrite: running the quick start again replaces its own earlier output.
"$app" configs/obstacle_slope.ini --overwrite "$@"
# Where the run wrote, from its resolved settings (the [output] section).
setting() {
  local key=$1
  shift
  "$app" configs/obstacle_slope.ini --dry-run "$@" 2>/dev/null | awk -v key="$key" '
    /^\[output\]/ { o = 1; next }  /^\[/ { o = 0 }
    o && index($0, key " = ") == 1 { sub("^" key " = ", ""); sub(/  # .*$/, ""); print; exit }'
}
out=$(setting dir "$@")
prefix=$(setting prefix "$@")
last=$(find "$out" -maxdepth 1 -name "${prefix}_[0-9]*.h5" 2>/dev/null | sort | tail -n 1)
if [ -z "$last" ]; then
  echo "quickstart: no snapshot in $out to render (output.snapshots = false?)"
  exit 0
fi
.venv/bin/python scripts/render_views.py "$last" -o "$out/figures"
echo "quickstart: the side, top and bed views of $last are in $out/figures/"
