#!/usr/bin/env python3
"""The seed scene's six observations for each run of a batch, side by side.

    python scripts/seed_robustness.py BATCH_FOLDER [--x 2,14] [--steady-from 100]
        [--grounded-from 20] [--times 160,240] [--track-from 200] [--need 4]
        [--require]

BATCH_FOLDER is what scripts/batch.py wrote for a sweep such as
configs/sweeps/seed_robustness.ini (the base run and small perturbations of
it). Each run's snapshots are measured as scripts/seed_observations.py measures
them; the defaults are the reduced scene's window (docs/seed_scene.md, "The
reduced scene in CI"). Prints a Markdown table, an observation a row and a run
a column, with how many runs each holds in; with --require exits 1 unless each
holds in at least --need of them.
"""
import argparse
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from seed_observations import add_window_arguments, observe, window  # noqa: E402


def short(n, v):
    """One observation's numbers, in a table cell."""
    def f(x):
        return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f}"
    if n == 1:
        return f"{f(v['speed_min'])}–{f(v['speed_max'])}"
    if n == 2:
        return f"Fr {f(v['froude_max'])}, {f(v['highest_h'])} H"
    if n == 3:
        return f(v["broken"])
    if n == 4:
        return " / ".join(f(x) for x in v["lee"])
    if n == 5:
        return f"{f(v['largest_share'])}, {f(v['fluid'])}; {f(v['in_large'])}"
    return f"{f(v['near'])} / {f(v['elsewhere'])}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("batch")
    add_window_arguments(ap, x="2,14", steady_from=100.0, grounded_from=20.0, times="160,240",
                         track_from=200.0)
    ap.add_argument("--need", type=int, default=4, help="runs an observation must hold in")
    ap.add_argument("--require", action="store_true",
                    help="exit 1 unless each observation holds in at least --need runs")
    a = ap.parse_args(argv)
    try:
        with open(os.path.join(a.batch, "batch.json")) as fh:
            runs = json.load(fh)["runs"]
    except (OSError, ValueError, KeyError) as e:
        print(f"seed_robustness.py: {a.batch}: no batch.py batch.json ({e})", file=sys.stderr)
        return 2
    w = window(a)
    base = runs[0]["vary"]
    heads, cols = [], []
    for r in runs:
        diff = [f"{k} = {v}" for k, v in r["vary"].items() if base.get(k) != v]
        heads.append(", ".join(diff) if diff else "base")
        try:
            rows, inlet = observe(os.path.join(a.batch, r["name"]), w, track_from=a.track_from)
        except ValueError as e:
            print(f"seed_robustness.py: {r['name']}: {e}", file=sys.stderr)
            return 2
        cols.append((rows, inlet))
    names = [row[0] for row in cols[0][0]]
    print("| observation | " + " | ".join(heads) + " | holds in |")
    print("| --- " * (len(heads) + 2) + "|")
    short_of = []
    for n, name in enumerate(names, 1):
        cells, held = [], 0
        for rows, _ in cols:
            row = rows[n - 1]
            held += bool(row[3])
            cells.append(short(n, row[4]) + (" ✓" if row[3] else " ✗"))
        if held < a.need:
            short_of.append(name)
        print(f"| {name} | " + " | ".join(cells) + f" | {held} of {len(cols)} |")
    inlets = ["—" if math.isnan(i) else f"{i:.2f}" for _, i in cols]
    print("| inlet fluid fraction (at most) | " + " | ".join(inlets) + " | |")
    print()
    if short_of:
        print(f"short of {a.need} of {len(cols)}: " + "; ".join(short_of))
    else:
        print(f"each observation holds in at least {a.need} of {len(cols)} runs")
    return 1 if (a.require and short_of) else 0


if __name__ == "__main__":
    sys.exit(main())
