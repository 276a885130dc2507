#!/usr/bin/env python3
"""The inclined film's error against resolution at a consistent h / spacing.

The film of configs/film.ini (depth 1, u_s = 1) at 10, 15, 20 and 30 layers, with
h = 2 spacings at every resolution: the ratio at which the cubic spline's
lattice sums are those of the continuum (the kernel sum within 1e-4 of 1/s^3,
the Laplacian's second moment within 5e-5 of 1 without the Morris term's
regularization; docs/model.md §1.5). Four settings side by side:

  shipped      physics.wall_velocity = mirrored, viscosity.regularization = 0.01
  walls        physics.wall_velocity = extrapolated, viscosity.regularization = 0.01
  interior     physics.wall_velocity = mirrored, viscosity.regularization = 1e-6
  consistent   physics.wall_velocity = extrapolated, viscosity.regularization = 1e-6

Each run: explicit viscosity at 0.9 x its limit (the steady state does not
depend on dt), correction.omega = 0.1 (at h = 2 s the shipped 0.6 overshoots, and 0.3 throws
particles off at 30 layers in the first corrected step), 10 x 10
particles across (the periodic width must be twice the search radius), 4 wall
layers (the support), run to t = 4 (the slowest mode's remainder below 1e-4),
on one thread each (two runs at a time), so that every number is reproducible:
the multi-threaded correction sums in another order, and the layers' late
arrangement near the free surface, which the error feels at the 1e-3 level,
follows the rounding.
The relative L2 error is against u(z) = (g_x / nu)(delta z - z^2 / 2) at the
layers' measured heights; the observed order between successive points is
log(e1 / e2) / log(s1 / s2).

Writes docs/data/film_resolution.csv, docs/img/film_resolution.png and the
table between the film-resolution markers of docs/validation.md.

    .venv/bin/python scripts/film_resolution.py            # ~15 min on 2 cores
    .venv/bin/python scripts/film_resolution.py --quick    # a smoke test: 2 settings, 10 and 15
                                                           # layers, to t = 1 (not converged)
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
BEGIN, END = "<!-- film-resolution:begin -->", "<!-- film-resolution:end -->"
H_FACTOR = 2.0
SETTINGS = {
    "shipped": {"physics.wall_velocity": "mirrored", "viscosity.regularization": "0.01"},
    "walls": {"physics.wall_velocity": "extrapolated", "viscosity.regularization": "0.01"},
    "interior": {"physics.wall_velocity": "mirrored", "viscosity.regularization": "1e-6"},
    "consistent": {"physics.wall_velocity": "extrapolated", "viscosity.regularization": "1e-6"},
}


def run(exe, layers, sets, end):
    """One film run to time `end`; returns (z, u, u_exact, wall seconds)."""
    with tempfile.TemporaryDirectory() as workdir:
        return run_in(exe, layers, sets, end, workdir)


def run_in(exe, layers, sets, end, workdir):
    s = 1.0 / layers
    dt = 0.9 * 0.125 * (H_FACTOR * s) ** 2  # 0.9 x the explicit viscous limit, nu = 1
    prof = os.path.join(workdir, "profile.csv")
    cmd = [exe, os.path.join(ROOT, "configs", "film.ini"), "--quiet", "--overwrite",
           "--profile-csv", prof, "--set", "output.snapshots=false",
           "--set", "output.diagnostics=false", "--set", f"output.dir={workdir}",
           "--set", f"scene.layers={layers}", "--set", f"scene.spacing={s:.12g}",
           "--set", "scene.width=10", "--set", "scene.wall_layers=4",
           "--set", f"kernel.h_factor={H_FACTOR}", "--set", f"time.dt={dt:.12g}",
           "--set", f"time.end={end}", "--set", "correction.omega=0.1", "--threads", "1"]
    for k, v in sets.items():
        cmd += ["--set", f"{k}={v}"]
    t0 = time.monotonic()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.monotonic() - t0
    if res.returncode != 0:
        sys.exit(f"glacier_sph failed ({res.returncode}): {' '.join(cmd)}\n{res.stderr}")
    z, u, ue = [], [], []
    with open(prof) as f:
        for row in csv.DictReader(f):
            z.append(float(row["z"]))
            u.append(float(row["u"]))
            ue.append(float(row["u_exact"]))
    return z, u, ue, wall


def rel_l2(u, ref):
    return math.sqrt(sum((a - b) ** 2 for a, b in zip(u, ref)) / sum(b * b for b in ref))


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--exe", default=os.path.join(ROOT, "build", "release", "glacier_sph"))
    ap.add_argument("--quick", action="store_true",
                    help="shipped and consistent at 10 and 15 layers to t = 1 (a smoke test)")
    ap.add_argument("--csv", default=os.path.join(ROOT, "docs", "data", "film_resolution.csv"))
    ap.add_argument("--img", default=os.path.join(ROOT, "docs", "img", "film_resolution.png"))
    ap.add_argument("--doc", default=os.path.join(ROOT, "docs", "validation.md"))
    args = ap.parse_args()

    layer_counts = [10, 15] if args.quick else [10, 15, 20, 30]
    settings = {k: SETTINGS[k] for k in ("shipped", "consistent")} if args.quick else SETTINGS
    end = 1 if args.quick else 4
    rows, results = [], {}
    jobs = [(name, n) for name in settings for n in layer_counts]
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
        futures = {job: pool.submit(run, args.exe, job[1], settings[job[0]], end) for job in jobs}
        for name, n in jobs:
            z, u, ue, wall = futures[(name, n)].result()
            e = rel_l2(u, ue)
            bed = (u[0] - ue[0]) / ue[0]
            results.setdefault(name, []).append((n, e, bed, z, u, ue))
            rows.append({"setting": name, "layers": n, "spacing": 1.0 / n,
                         "h_over_spacing": H_FACTOR, "relative_l2": e,
                         "bed_layer_relative": bed, "wall_s": round(wall, 1)})
            print(f"{name} {n} layers: relative L2 {e:.4g}, bed layer {bed:+.4f} "
                  f"({wall:.0f} s)", flush=True)

    write_rows(args.csv, rows)

    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        for name, mark in (("shipped", "o-"), ("walls", "v--"), ("interior", "^--"),
                           ("consistent", "s-")):
            if name not in results:
                continue
            sp = [1.0 / r[0] for r in results[name]]
            ax[0].loglog(sp, [r[1] for r in results[name]], mark, label=name)
        sp = [1.0 / n for n in layer_counts]
        e0 = results["consistent"][0][1]
        for p, style in ((1, ":"), (2, "--")):
            ax[0].loglog(sp, [e0 * (s / sp[0]) ** p for s in sp], style, color="gray",
                         label=f"order {p}")
        ax[0].set_xlabel("spacing (depth 1)")
        ax[0].set_ylabel("relative L2 error")
        ax[0].set_title("film, h = 2 spacings")
        ax[0].legend()
        for n, e, bed, z, u, ue in results["consistent"]:
            ax[1].plot([100 * (a - b) / b for a, b in zip(u, ue)], z, ".-", label=f"{n} layers")
        ax[1].axvline(0, color="gray", lw=0.8)
        ax[1].set_xlabel("layer error, consistent setting [%]")
        ax[1].set_ylabel("z")
        ax[1].legend()
        fig.tight_layout()
        os.makedirs(os.path.dirname(args.img), exist_ok=True)
        fig.savefig(args.img, dpi=110)
    except ImportError:
        print("matplotlib not installed: no plot", file=sys.stderr)

    lines = [BEGIN, "",
             f"Generated by `scripts/film_resolution.py`{' --quick' if args.quick else ''}; data "
             "in `docs/data/film_resolution.csv`, plot `docs/img/film_resolution.png`.", "",
             "| setting | wall velocity | regularization | layers | relative L2 error "
             "| observed order | bed layer |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, sets in settings.items():
        for k, (n, e, bed, *_) in enumerate(results[name]):
            order = ""
            if k > 0:
                n0, e0 = results[name][k - 1][0], results[name][k - 1][1]
                order = f"{math.log(e0 / e) / math.log(n / n0):.2f}"
            lines.append(f"| {name} | {sets['physics.wall_velocity']} "
                         f"| {sets['viscosity.regularization']} | {n} | {e:.3e} | {order} "
                         f"| {100 * bed:+.1f} % |")
    write_section(args.doc, BEGIN, END, lines)


if __name__ == "__main__":
    main()
