#!/usr/bin/env python3
"""Render the paper's views of an obstacle-slope snapshot as PNGs.

    python scripts/render_views.py out/obstacle_slope/snapshot_000020.h5 [-o DIR]

Writes STEM_side.png (paper Fig. 1: the slope seen from the side, in the lab
frame), STEM_top.png (Figs. 2-4: from above, each cluster its own colour, fluid
dark blue and small, cluster particles and solids larger) and STEM_bed.png
(Fig. 5: the lowest ice layer seen from below the bed, cluster particles warm,
fluid cool). A cluster's colour is keyed on its smallest particle id, so it
stays the same from one snapshot to the next while that particle stays in it.
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from glacier_tools import read_snapshot  # noqa: E402
from glacier_tools.seed import SlopeGeometry, cluster_keys, key_hue  # noqa: E402

FLUID_BLUE = (0.05, 0.1, 0.45)
SOLID_GREY = (0.55, 0.55, 0.55)


def cluster_colours(keys):
    """Distinct, stable colours: hue from the key, full saturation."""
    hue = key_hue(keys)
    hsv = np.stack([hue, np.full_like(hue, 0.8), np.full_like(hue, 0.95)], axis=1)
    return mcolors.hsv_to_rgb(hsv)


def warm_colours(keys):
    """Warm colours (red to yellow) per cluster, for the bed view."""
    hue = 0.0 + 0.15 * key_hue(keys)
    sat = 0.75 + 0.25 * np.mod(np.asarray(keys, dtype=float) * 0.37, 1.0)
    hsv = np.stack([hue, sat, np.full_like(hue, 1.0)], axis=1)
    return mcolors.hsv_to_rgb(hsv)


def title(snap, what):
    return f"{what}, t = {snap.time:g} (step {snap.step})"


def side_view(snap, g, path):
    pos = snap["position"]
    X, Z = g.to_lab(pos)
    solid = ~snap.fluid
    keys = cluster_keys(snap)
    fig, ax = plt.subplots(figsize=(12, 3.6), dpi=110)
    ax.scatter(X[solid], Z[solid], s=4, c=[SOLID_GREY], linewidths=0, label="solid")
    fl = snap.fluid & (keys < 0)
    cl = snap.fluid & (keys >= 0)
    ax.scatter(X[fl], Z[fl], s=3, c=[FLUID_BLUE], linewidths=0, label="fluid ice")
    if cl.any():
        ax.scatter(X[cl], Z[cl], s=6, c=cluster_colours(keys[cl]), linewidths=0,
                   label="cluster ice")
    ax.set_aspect("equal")
    ax.set_xlabel("horizontal distance [L]")
    ax.set_ylabel("height [L]")
    ax.set_title(title(snap, f"side view (slope {g.angle_deg:g} deg)"))
    ax.legend(loc="upper right", fontsize=8, markerscale=3)
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight", pad_inches=0.05)  # no empty margins at equal aspect
    plt.close(fig)


def top_view(snap, g, path):
    pos = snap["position"]
    keys = cluster_keys(snap)
    fig, ax = plt.subplots(figsize=(12, 3.8), dpi=110)
    ax.add_patch(plt.Rectangle((0, 0), g.length, g.width, color=(0.9, 0.9, 0.88), zorder=0))
    # Draw from the bed up, so the ice surface is what is seen from above.
    order = np.argsort(pos[:, 2])
    solid = (~snap.fluid)[order] & (pos[order, 2] > 0)  # the pillar and walls, not the bed
    fl = snap.fluid[order] & (keys[order] < 0)
    cl = snap.fluid[order] & (keys[order] >= 0)
    o = order
    ax.scatter(pos[o][fl, 0], pos[o][fl, 1], s=3, c=[FLUID_BLUE], linewidths=0, zorder=2)
    if cl.any():
        ax.scatter(pos[o][cl, 0], pos[o][cl, 1], s=14, c=cluster_colours(keys[o][cl]),
                   linewidths=0, zorder=2)
    ax.scatter(pos[o][solid, 0], pos[o][solid, 1], s=14, c=[SOLID_GREY], linewidths=0, zorder=3)
    ax.set_xlim(-1, g.length + 1)
    ax.set_ylim(0, g.width)
    ax.set_aspect("equal")
    ax.set_xlabel("x, down the slope [L]")
    ax.set_ylabel("y [L]")
    n_cl = len(np.unique(keys[keys >= 0]))
    ax.set_title(title(snap, f"top view: {n_cl} clusters (colours), fluid dark blue"))
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight", pad_inches=0.05)  # no empty margins at equal aspect
    plt.close(fig)


def bed_view(snap, g, path):
    pos = snap["position"]
    keys = cluster_keys(snap)
    bottom = snap.fluid & (pos[:, 2] < g.spacing)
    fl = bottom & (keys < 0)
    cl = bottom & (keys >= 0)
    pillar = (~snap.fluid) & (pos[:, 2] > 0) & (pos[:, 2] < g.spacing)
    fig, ax = plt.subplots(figsize=(12, 3.8), dpi=110)
    # Seen from below: y runs the other way.
    ax.scatter(pos[fl, 0], pos[fl, 1], s=12, c=[(0.2, 0.45, 0.95)], linewidths=0,
               label="fluid (cool)")
    if cl.any():
        ax.scatter(pos[cl, 0], pos[cl, 1], s=12, c=warm_colours(keys[cl]), linewidths=0,
                   label="cluster (warm)")
    ax.scatter(pos[pillar, 0], pos[pillar, 1], s=12, c=[SOLID_GREY], linewidths=0, label="pillar")
    ax.set_xlim(-1, g.length + 1)
    ax.set_ylim(g.width, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("x, down the slope [L]")
    ax.set_ylabel("y (seen from below) [L]")
    ax.set_title(title(snap, "bed view: lowest ice layer from below"))
    ax.legend(loc="upper right", fontsize=8, markerscale=2)
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight", pad_inches=0.05)  # no empty margins at equal aspect
    plt.close(fig)


VIEWS = {"side": side_view, "top": top_view, "bed": bed_view}


def render(snapshot, outdir=None, views=("side", "top", "bed")):
    snap = read_snapshot(snapshot)
    g = SlopeGeometry.from_snapshot(snap)
    outdir = outdir or os.path.dirname(snapshot) or "."
    os.makedirs(outdir, exist_ok=True)
    stem = os.path.splitext(os.path.basename(snapshot))[0]
    written = []
    for v in views:
        path = os.path.join(outdir, f"{stem}_{v}.png")
        VIEWS[v](snap, g, path)
        written.append(path)
    return written


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("snapshot", nargs="+", help="obstacle-slope snapshot(s) (.h5)")
    ap.add_argument("-o", "--outdir", help="folder for the PNGs (default: beside the snapshot)")
    ap.add_argument("--views", default="side,top,bed", help="comma-separated: side, top, bed")
    args = ap.parse_args()
    views = [v.strip() for v in args.views.split(",") if v.strip()]
    bad = [v for v in views if v not in VIEWS]
    if bad:
        ap.error(f"unknown view(s) {bad}; choose from {sorted(VIEWS)}")
    try:
        for s in args.snapshot:
            for path in render(s, args.outdir, views):
                print(path)
    except ValueError as e:
        print(f"render_views.py: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
