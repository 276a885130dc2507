#!/usr/bin/env python3
"""Convergence of the inclined film against its analytic solution.

Two studies, both with the implicit viscosity (viscosity.method = implicit),
which lets the time step be chosen freely:

  resolution  the steady profile: 10, 15 and 20 layers across the depth
              (scene.resolution 1, 1.5, 2), dt = 0.005 / r, run to t = 4
              (10 decay times of the slowest mode, whose remainder is then
              below 1e-4 of the surface speed), relative L2 error against
              u(z) = (g_x / nu) (delta z - z^2 / 2); and the same with h/s
              growing, kernel.h_factor = sqrt(r).
  time step   the start-up from rest at t = 0.2 (half the slowest decay time),
              10 layers, dt from 0.02 to 0.00125: relative L2 error against
              the analytic transient (the series below), against the dt -> 0
              limit at the same resolution (Richardson extrapolation of the two
              finest runs: the temporal error alone), and the change to the run
              at half the step. The limit's own error against the analytic
              transient is the spatial error alone.

Start-up from rest, z in [0, delta], u(0) = 0, du/dz(delta) = 0:
  u(z, t) = u_s(z) - (2 g_x / (nu delta)) sum_k sin(l_k z) exp(-nu l_k^2 t) / l_k^3,
  l_k = (2k + 1) pi / (2 delta).

The observed order between successive points is log(e1 / e2) / log(step1 / step2).
Writes docs/data/convergence.csv, docs/img/convergence.png, and the results
section of docs/stability.md (between its convergence markers).

    .venv/bin/python scripts/convergence.py            # ~8 min on 2 cores
    .venv/bin/python scripts/convergence.py --quick    # fewer points (2 resolutions, 3 steps), for testing
"""
import argparse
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
NU, GX, DEPTH = 1.0, 2.0, 1.0  # configs/film.ini: u_s = g_x delta^2 / (2 nu) = 1
BEGIN, END = "<!-- convergence:begin -->", "<!-- convergence:end -->"


def transient(z, t, terms=2000):
    """Analytic film velocity at height z, time t after the start from rest."""
    steady = GX / NU * (DEPTH * z - 0.5 * z * z)
    s = 0.0
    for k in range(terms):
        lam = (2 * k + 1) * math.pi / (2 * DEPTH)
        e = math.exp(-NU * lam * lam * t)
        if e < 1e-300:
            break
        s += math.sin(lam * z) * e / lam**3
    return steady - 2 * GX / (NU * DEPTH) * s


def run_film(exe, sets, workdir):
    """Runs the film; returns (z, u, wall seconds, summary text)."""
    prof = os.path.join(workdir, "profile.csv")
    cmd = [exe, os.path.join(ROOT, "configs", "film.ini"), "--quiet", "--overwrite",
           "--profile-csv", prof, "--set", "output.snapshots=false",
           "--set", "output.diagnostics=false", "--set", f"output.dir={workdir}",
           "--set", "viscosity.method=implicit", "--set", "viscosity.tolerance=1e-10",
           "--set", "viscosity.max_iterations=2000"]
    for k, v in sets.items():
        cmd += ["--set", f"{k}={v}"]
    t0 = time.monotonic()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.monotonic() - t0
    if res.returncode != 0:
        sys.exit(f"glacier_sph failed ({res.returncode}): {' '.join(cmd)}\n{res.stderr}")
    z, u = [], []
    with open(prof) as f:
        for row in csv.DictReader(f):
            z.append(float(row["z"]))
            u.append(float(row["u"]))
    return z, u, wall, res.stdout


def rel_l2(u, ref):
    num = sum((a - b) ** 2 for a, b in zip(u, ref))
    den = sum(b * b for b in ref)
    return math.sqrt(num / den)


def orders(steps, errors):
    out = [None]
    for k in range(1, len(steps)):
        e0, e1 = errors[k - 1], errors[k]
        out.append(math.log(e0 / e1) / math.log(steps[k - 1] / steps[k]) if e0 > 0 and e1 > 0 else None)
    return out


def fmt_order(p):
    return "" if p is None else f"{p:.2f}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--exe", default=os.path.join(ROOT, "build", "release", "glacier_sph"))
    ap.add_argument("--quick", action="store_true", help="2 resolutions and 3 time steps (for testing)")
    ap.add_argument("--csv", default=os.path.join(ROOT, "docs", "data", "convergence.csv"))
    ap.add_argument("--img", default=os.path.join(ROOT, "docs", "img", "convergence.png"))
    ap.add_argument("--doc", default=os.path.join(ROOT, "docs", "stability.md"))
    args = ap.parse_args()

    rows = []
    with tempfile.TemporaryDirectory() as work:
        # --- resolution ------------------------------------------------
        resolutions = [1, 1.5] if args.quick else [1, 1.5, 2]
        res_err = []
        for r in resolutions:
            # time.dt is divided by r^2 by scene.resolution: 0.005 r gives 0.005 / r.
            z, u, wall, _ = run_film(args.exe, {"scene.resolution": r, "time.dt": 0.005 * r,
                                                "time.end": 4, "correction.chebyshev": 0.95}, work)
            exact = [GX / NU * (DEPTH * zz - 0.5 * zz * zz) for zz in z]
            e = rel_l2(u, exact)
            res_err.append(e)
            rows.append({"study": "resolution", "layers": round(10 * r), "dt": 0.005 / r, "t": 4,
                         "error_analytic": e, "change_to_half_dt": "", "wall_s": round(wall, 2)})
            print(f"resolution {round(10 * r)} layers: relative L2 error {e:.4g} ({wall:.1f} s)", flush=True)
        spacings = [0.1 / r for r in resolutions]
        res_orders = orders(spacings, res_err)

        # --- resolution with h/s growing as sqrt(r) ----------------------
        # The same runs with kernel.h_factor = sqrt(r), so the neighbour
        # count grows as the spacing falls. Jacobi updates under-relaxed
        # (omega 0.3, no Chebyshev): at h/s = 1.5 the shipped 0.6 and 0.95
        # overshoot and throw particles through the bed.
        grow_err, grow_h = [], []
        for r in resolutions:
            hf = math.sqrt(r)
            z, u, wall, _ = run_film(args.exe, {"scene.resolution": r, "time.dt": 0.005 * r,
                                                "time.end": 4, "kernel.h_factor": f"{hf:.6f}",
                                                "correction.omega": 0.3}, work)
            exact = [GX / NU * (DEPTH * zz - 0.5 * zz * zz) for zz in z]
            e = rel_l2(u, exact)
            grow_err.append(e)
            grow_h.append(hf)
            rows.append({"study": "resolution_h_growing", "layers": round(10 * r), "dt": 0.005 / r,
                         "t": 4, "error_analytic": e, "change_to_half_dt": "",
                         "wall_s": round(wall, 2)})
            print(f"resolution {round(10 * r)} layers, h/s {hf:.3f}: relative L2 error {e:.4g} "
                  f"({wall:.1f} s)", flush=True)
        grow_orders = orders(spacings, grow_err)

        # --- time step -------------------------------------------------
        dts = [0.02, 0.01, 0.005] if args.quick else [0.02, 0.01, 0.005, 0.0025, 0.00125]
        T = 0.2
        profiles = []
        for dt in dts:
            z, u, wall, _ = run_film(args.exe, {"time.dt": dt, "time.end": T}, work)
            profiles.append((dt, z, u, wall))
        dt_err, dt_self = [], []
        for k, (dt, z, u, wall) in enumerate(profiles):
            exact = [transient(zz, T) for zz in z]
            e = rel_l2(u, exact)
            # The change to the run at half the step: for order p it falls by 2^p
            # per halving, whatever the spatial error (the same in both runs).
            es = rel_l2(u, profiles[k + 1][2]) if k + 1 < len(profiles) else None
            dt_err.append(e)
            dt_self.append(es)
            rows.append({"study": "time_step", "layers": 10, "dt": dt, "t": T, "error_analytic": e,
                         "change_to_half_dt": "" if es is None else es, "wall_s": round(wall, 2)})
            print(f"dt {dt}: error vs analytic {e:.4g}, change to dt/2 {es} ({wall:.1f} s)", flush=True)
        dt_orders = orders(dts, dt_err)
        self_orders = orders(dts[:-1], dt_self[:-1]) + [None]
        # The dt -> 0 limit at this resolution, by Richardson extrapolation of
        # the two finest runs (first order: u_0 = 2 u(dt/2) - u(dt)). Its
        # distance from the analytic transient is the spatial error alone;
        # each run's distance from it, the temporal error alone.
        z0 = profiles[-1][1]
        u0 = [2 * b - a for a, b in zip(profiles[-2][2], profiles[-1][2])]
        exact0 = [transient(zz, T) for zz in z0]
        space_err = rel_l2(u0, exact0)
        norm0 = math.sqrt(sum(b * b for b in exact0))
        dt_time = [math.sqrt(sum((a - b) ** 2 for a, b in zip(u, u0))) / norm0
                   for _, _, u, _ in profiles]
        time_orders = orders(dts, dt_time)
        for row, et in zip([r for r in rows if r["study"] == "time_step"], dt_time):
            row["error_to_dt0_limit"] = et
        for row in rows:
            row.setdefault("error_to_dt0_limit", "")
        print(f"spatial error of the dt -> 0 limit: {space_err:.4g}", flush=True)

    write_rows(args.csv, rows)

    # --- plot ----------------------------------------------------------
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        ax[0].loglog(spacings, res_err, "o-", label="h = spacing")
        ax[0].loglog(spacings, grow_err, "s--", label="h/s = sqrt(layers / 10)")
        ax[0].set_xlabel("spacing (depth 1)")
        ax[0].set_ylabel("relative L2 error")
        ax[0].set_title("resolution")
        ax[0].legend()
        ax[1].loglog(dts, dt_err, "o-", label="vs analytic transient")
        ax[1].loglog(dts[:-1], dt_self[:-1], "s--", label="change to the run at dt / 2")
        ax[1].loglog(dts[:-1], dt_time[:-1], "^-", label="vs the dt → 0 limit")
        ax[1].axhline(space_err, color="gray", lw=0.8, ls="-.", label="spatial error (dt → 0)")
        ref = [dt_self[0] * d / dts[0] for d in dts[:-1]]
        ax[1].loglog(dts[:-1], ref, ":", color="gray", label="order 1")
        ax[1].set_xlabel("dt")
        ax[1].set_title(f"time step (t = {T})")
        ax[1].legend()
        fig.tight_layout()
        os.makedirs(os.path.dirname(args.img), exist_ok=True)
        fig.savefig(args.img, dpi=110)
    except ImportError:
        print("matplotlib not installed: no plot", file=sys.stderr)

    # --- doc section ---------------------------------------------------
    lines = [BEGIN, "",
             f"Generated by `scripts/convergence.py`{' --quick' if args.quick else ''}; data in "
             "`docs/data/convergence.csv`, plot `docs/img/convergence.png`.", "",
             "**Resolution** (steady profile at t = 4, implicit viscosity, dt = 0.005 / r):", "",
             "| layers | spacing | relative L2 error | observed order |", "| --- | --- | --- | --- |"]
    for r, s, e, p in zip(resolutions, spacings, res_err, res_orders):
        lines.append(f"| {round(10 * r)} | {s:.4g} | {e:.3e} | {fmt_order(p)} |")
    lines += ["", "**Resolution with h/s growing** (the same runs with kernel.h_factor = "
              "sqrt(layers / 10), correction.omega = 0.3):", "",
              "| layers | h / spacing | relative L2 error | observed order |",
              "| --- | --- | --- | --- |"]
    for r, hf, e, p in zip(resolutions, grow_h, grow_err, grow_orders):
        lines.append(f"| {round(10 * r)} | {hf:.3f} | {e:.3e} | {fmt_order(p)} |")
    lines += ["", f"**Time step** (start-up from rest at t = {T}, 10 layers, implicit viscosity). "
              "The dt → 0 limit is the Richardson extrapolation of the two finest runs, "
              "2 u(dt/2) − u(dt); its own error against the analytic transient, the spatial error, "
              f"is **{space_err:.3e}**.", "",
              "| dt | error vs analytic | order | error vs the dt → 0 limit | order "
              "| change to the run at dt / 2 | order |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for dt, e, p, et, pt, es, ps in zip(dts, dt_err, dt_orders, dt_time, time_orders, dt_self,
                                         self_orders):
        lines.append(f"| {dt:g} | {e:.3e} | {fmt_order(p)} | {et:.3e} | {fmt_order(pt)} "
                     f"| {'' if es is None else f'{es:.3e}'} | {fmt_order(ps)} |")
    write_section(args.doc, BEGIN, END, lines)


if __name__ == "__main__":
    main()
