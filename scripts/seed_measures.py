#!/usr/bin/env python3
"""Measure the paper's observations in an obstacle-slope run, from its snapshots.

    python scripts/seed_measures.py out/obstacle_slope [-o DIR] [--times 2000,4000]

For every snapshot: in x-bands upstream of, beside and downstream of the pillar,
the number of clusters present, their mean size counted within the band, the
share of the band's ice in its biggest piece, and the fluid fraction
(observations 1 and 2: large clusters break up at the pillar and merge again
downstream); and the fluid
fraction of the lowest ice layer near the pillar and elsewhere downstream of
its upstream edge (observation 3: seen from the bed, the region round the
pillar stays fluid). Writes seed_measures.csv and seed_measures.png to DIR
(default: the run's folder) and prints a Markdown table at the chosen times.
"""
import argparse
import csv
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from glacier_tools import read_snapshot, snapshot_files  # noqa: E402
from glacier_tools.seed import Bands, SlopeGeometry, band_measures, bed_fluid_fraction  # noqa: E402

BANDS = ("upstream", "beside", "downstream", "far_downstream")
MEASURES = ("ice", "clusters", "mean_cluster_size", "biggest_share", "fluid_fraction")


def measure_run(folder, prefix="snapshot", near=4.0):
    rows = []
    for path in snapshot_files(folder, prefix):
        snap = read_snapshot(path)
        g = SlopeGeometry.from_snapshot(snap)
        bands = Bands.around_pillar(g)
        row = {"time": snap.time, "step": snap.step, "ice": int(snap.fluid.sum())}
        for name, m in band_measures(snap, g, bands).items():
            for k, v in m.items():
                row[f"{name}_{k}"] = v
        bed = bed_fluid_fraction(snap, g, near=near)
        row.update({f"bed_fluid_{k}": v for k, v in bed.items()})
        rows.append(row)
    if not rows:
        raise ValueError(f"{folder}: no snapshots named {prefix}_NNNNNN.h5")
    return rows, bands


def write_csv(rows, path):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)


def plot(rows, bands, path, title):
    t = np.array([r["time"] for r in rows])
    fig, ax = plt.subplots(4, 1, figsize=(7, 10), sharex=True, dpi=110)
    for b in BANDS:
        lo, hi = bands.edges[b]
        label = f"{b} (x {lo:g}-{hi:g})"
        ax[0].plot(t, [r[f"{b}_clusters"] for r in rows], "o-", ms=3, label=label)
        ax[1].plot(t, [r[f"{b}_mean_cluster_size"] for r in rows], "o-", ms=3, label=label)
        ax[2].plot(t, [r[f"{b}_fluid_fraction"] for r in rows], "o-", ms=3, label=label)
    ax[0].set_ylabel("clusters in band")
    ax[1].set_ylabel("mean cluster size\nwithin the band")
    ax[1].set_yscale("log")
    ax[2].set_ylabel("fluid fraction\nof the band's ice")
    ax[3].plot(t, [r["bed_fluid_near"] for r in rows], "o-", ms=3, label="near the pillar")
    ax[3].plot(t, [r["bed_fluid_elsewhere"] for r in rows], "o-", ms=3, label="elsewhere")
    ax[3].set_ylabel("fluid fraction of\nthe bed layer")
    ax[3].set_xlabel("time [L/U]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def markdown(rows, times):
    by_time = {round(r["time"], 6): r for r in rows}
    out = ["| t | band | ice | clusters | mean cluster size in band | biggest piece's share "
           "| fluid fraction | bed fluid near / elsewhere |",
           "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for t in times:
        r = by_time.get(round(t, 6))
        if r is None:
            continue
        for b in BANDS:
            bed = (f"{r['bed_fluid_near']:.2f} / {r['bed_fluid_elsewhere']:.2f}"
                   if b == "beside" else "")
            out.append(f"| {t:g} | {b} | {r[f'{b}_ice']} | {r[f'{b}_clusters']} | "
                       f"{r[f'{b}_mean_cluster_size']:.1f} | "
                       f"{r[f'{b}_biggest_share']:.2f} | "
                       f"{r[f'{b}_fluid_fraction']:.2f} | {bed} |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="output folder of an obstacle-slope run")
    ap.add_argument("--prefix", default="snapshot", help="snapshot prefix (output.prefix)")
    ap.add_argument("-o", "--outdir", help="where to write the CSV and PNG (default: folder)")
    ap.add_argument("--times", default="1000,2000,3000,4000",
                    help="comma-separated times for the printed table")
    ap.add_argument("--near", type=float, default=4.0,
                    help="spacings from the pillar surface that count as near it (bed)")
    args = ap.parse_args()
    try:
        rows, bands = measure_run(args.folder, args.prefix, args.near)
    except ValueError as e:
        print(f"seed_measures.py: error: {e}", file=sys.stderr)
        return 2
    outdir = args.outdir or args.folder
    os.makedirs(outdir, exist_ok=True)
    write_csv(rows, os.path.join(outdir, "seed_measures.csv"))
    plot(rows, bands, os.path.join(outdir, "seed_measures.png"), f"{args.folder}")
    times = [float(x) for x in args.times.split(",") if x.strip()]
    print(markdown(rows, times))
    print(f"\nwrote {os.path.join(outdir, 'seed_measures.csv')} and "
          f"{os.path.join(outdir, 'seed_measures.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
