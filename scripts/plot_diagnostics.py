#!/usr/bin/env python3
"""Plot a run's diagnostics.csv: density error, correction iterations, clusters
and kinetic energy against simulated time, as one PNG.

    python scripts/plot_diagnostics.py out/diagnostics.csv -o out/diagnostics.png
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from glacier_tools import read_diagnostics  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv", help="diagnostics.csv of a run")
    ap.add_argument("-o", "--output", help="PNG to write (default: beside the CSV)")
    args = ap.parse_args()
    d = read_diagnostics(args.csv)
    out = args.output or os.path.join(os.path.dirname(args.csv) or ".", "diagnostics.png")
    t = d["time"]
    fig, ax = plt.subplots(4, 1, figsize=(7, 9), sharex=True, dpi=110)
    ax[0].semilogy(t, d["max_density_error"].clip(1e-12), label="max")
    ax[0].semilogy(t, d["mean_density_error"].clip(1e-12), label="mean")
    ax[0].set_ylabel("density error")
    ax[0].legend(fontsize=8)
    ax[1].plot(t, d["iterations"], lw=0.8)
    ax[1].set_ylabel("correction iterations")
    ax[2].plot(t, d["clusters"], lw=0.8, label="clusters")
    ax[2].plot(t, d["largest_cluster"], lw=0.8, label="largest cluster")
    ax[2].set_ylabel("clusters")
    ax[2].legend(fontsize=8)
    ax[3].plot(t, d["kinetic_energy"], lw=0.8)
    ax[3].set_ylabel("kinetic energy")
    ax[3].set_xlabel("simulated time")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out)
    print(f"wrote {out}: {len(t)} steps, t = {t[0]:g} .. {t[-1]:g}")


if __name__ == "__main__":
    main()
