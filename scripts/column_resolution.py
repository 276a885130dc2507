#!/usr/bin/env python3
"""The hydrostatic column's spurious motion against resolution.

configs/column_at_rest.ini (the open box, h = spacing, the settings that hold
it within 1e-3 sqrt(gH) at resolution 1) and configs/column.ini (the
defaults), each at scene.resolution 1, 1.5 and 2: the spacing divided by r,
the particle counts multiplied by it (8 x 8 x 20 becomes 16 x 16 x 40), dt
divided by r^2, the same time span (t = 10; the ramp of 5 time units kept).
The column is at rest in the continuum, so every speed is error. Measured from
diagnostics.csv (max_speed, in units of sqrt(gH), H the column's height): the
largest over the run and over its second half, and the worst density error
at a step's end. One thread per run, two runs at a time.

Writes docs/data/column_resolution.csv, docs/img/column_resolution.png and the
table between the column-resolution markers of docs/validation.md.

    .venv/bin/python scripts/column_resolution.py              # ~15 min on 2 cores
    .venv/bin/python scripts/column_resolution.py --from-csv   # the figure and table again
"""
import argparse
import concurrent.futures
import csv
import math
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from glacier_tools.report import write_rows, write_section  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BEGIN, END = "<!-- column-resolution:begin -->", "<!-- column-resolution:end -->"
CONFIGS = {"at rest": "column_at_rest.ini", "defaults": "column.ini"}
HEIGHT = 20.0  # 20 layers of spacing 1 at every resolution: sqrt(gH) = sqrt(20), g = 1


def run(exe, config, r):
    with tempfile.TemporaryDirectory() as work:
        cmd = [exe, os.path.join(ROOT, "configs", config), "--quiet", "--overwrite",
               "--threads", "1", "--set", f"scene.resolution={r}",
               "--set", "output.snapshots=false", "--set", f"output.dir={work}"]
        t0 = time.monotonic()
        res = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.monotonic() - t0
        if res.returncode != 0:
            sys.exit(f"glacier_sph failed ({res.returncode}): {' '.join(cmd)}\n{res.stderr}")
        with open(os.path.join(work, "diagnostics.csv")) as f:
            rows = list(csv.DictReader(f))
    scale = math.sqrt(HEIGHT)
    t = [float(x["time"]) for x in rows]
    speed = [float(x["max_speed"]) / scale for x in rows]
    err = [float(x["final_max_density_error"]) for x in rows]
    half = t[-1] / 2
    late = [s for tt, s in zip(t, speed) if tt > half]
    peak = max(range(len(speed)), key=lambda k: speed[k])
    return {"steps": len(rows), "peak": speed[peak], "peak_time": t[peak], "late": max(late),
            "worst_density_error": max(err), "wall_s": round(wall, 1)}


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--exe", default=os.path.join(ROOT, "build", "release", "glacier_sph"))
    ap.add_argument("--csv", default=os.path.join(ROOT, "docs", "data", "column_resolution.csv"))
    ap.add_argument("--doc", default=os.path.join(ROOT, "docs", "validation.md"))
    ap.add_argument("--img", default=os.path.join(ROOT, "docs", "img", "column_resolution.png"))
    ap.add_argument("--from-csv", action="store_true",
                    help="no runs: the figure and the table from the CSV a run wrote")
    args = ap.parse_args()
    resolutions = [1, 1.5, 2]
    rows = []
    if args.from_csv:
        with open(args.csv) as f:
            for x in csv.DictReader(f):
                rows.append({k: (x[k] if k == "settings" else float(x[k])) for k in x})
        for x in rows:
            x["steps"] = int(x["steps"])
    else:
        jobs = [(name, r) for name in CONFIGS for r in resolutions]
        with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
            futures = {job: pool.submit(run, args.exe, CONFIGS[job[0]], job[1]) for job in jobs}
            for name, r in jobs:
                m = futures[(name, r)].result()
                rows.append({"settings": name, "resolution": r, "spacing": 1 / r, **m})
                print(f"{name} r={r}: {m}", flush=True)
        write_rows(args.csv, rows)
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 4))
        for name, color in (("at rest", "C0"), ("defaults", "C1")):
            mine = [x for x in rows if x["settings"] == name]
            sp = [x["spacing"] for x in mine]
            ax.loglog(sp, [x["peak"] for x in mine], "o-", color=color,
                      label=f"{name}: largest over the run")
            ax.loglog(sp, [x["late"] for x in mine], "s--", color=color,
                      label=f"{name}: largest over t > 5")
        ax.axhline(1e-3, color="gray", lw=0.8, ls=":")
        ax.set_xlabel("spacing (the column 20 high)")
        ax.set_ylabel("speed / sqrt(gH)")
        ax.set_title("hydrostatic column in a box")
        ax.legend(fontsize=8)
        fig.tight_layout()
        os.makedirs(os.path.dirname(args.img), exist_ok=True)
        fig.savefig(args.img, dpi=110)
    except ImportError:
        print("matplotlib not installed: no plot", file=sys.stderr)
    lines = [BEGIN, "", "Generated by `scripts/column_resolution.py`; data in "
             "`docs/data/column_resolution.csv`, plot `docs/img/column_resolution.png`. Speeds in "
             "√(gH).", "",
             "| settings | resolution | particles across × deep | steps | largest speed (at t) "
             "| largest over t > 5 | worst density error |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for x in rows:
        n = round(8 * x["resolution"])
        lines.append(f"| {x['settings']} | {x['resolution']:g} | {n} × {round(20 * x['resolution'])} "
                     f"| {x['steps']} | {x['peak']:.2e} ({x['peak_time']:.2f}) | {x['late']:.2e} "
                     f"| {x['worst_density_error']:.1e} |")
    write_section(args.doc, BEGIN, END, lines)


if __name__ == "__main__":
    main()
