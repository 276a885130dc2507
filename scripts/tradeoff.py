#!/usr/bin/env python3
"""Measure the speed/accuracy trade of the solver's settings.

Runs sweeps of glacier_sph over problems with a known answer and writes
docs/tradeoff.md (tables, the Pareto front of each problem), one plot per
problem (error against wall time) and a CSV of every run:

  film        the inclined Newtonian film: relative L2 error of the velocity
              profile against the analytic solution (docs/model.md section 2.1)
  column      the hydrostatic column: peak spurious speed (the exact answer
              is rest) and the mean density error
  dam_break   the coarse dam break to t = 0.4 s: surge-front position against
              the finest run, and the mean density error

Sweeps: density tolerance, iteration cap, correction method, Chebyshev
acceleration, the kept denominator (correction.denominator) and the
linearized rounds (correction.linearize) and their updates (Jacobi or
Orthomin, correction.linear_update), time step
(CFL number; for the film, the fraction of the explicit viscous limit),
explicit against implicit viscosity (the film, at up to 16x the explicit
limit), resolution, and the accuracy presets.

    .venv/bin/python scripts/tradeoff.py                  # every sweep, ~7 min on 2 cores (--repeats 3: ~20)
    .venv/bin/python scripts/tradeoff.py --only film      # one problem
    .venv/bin/python scripts/tradeoff.py --quick          # one point per sweep, for testing

Wall times are medians of --repeats runs (default 1; noisy machines want 3).
"""
import argparse
import csv
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# The film's explicit viscous limit 0.125 h^2 / nu at spacing 0.1, nu = 1.
FILM_LIMIT = 0.125 * 0.1**2


def film_resolution(layers):
    s = 1.0 / layers
    return {
        "scene.layers": layers,
        "scene.width": max(6, round(0.6 / s)),
        "scene.wall_layers": 3,
        "scene.spacing": s,
        "time.dt": 0.9 * 0.125 * s * s,
    }


def sweeps():
    """(problem, sweep, label, overrides) of every run."""
    runs = []
    # --- film ------------------------------------------------------------
    for tol in ["1e-2", "1e-3", "5e-4", "1e-4"]:
        runs.append(("film", "tolerance", tol, {"correction.tolerance": tol}))
    for cap in [1, 3, 10]:
        runs.append(("film", "cap", str(cap),
                     {"correction.tolerance": "1e-4", "correction.max_iterations": cap}))
    runs.append(("film", "method", "gradient_shift", {"correction.method": "gradient_shift"}))
    runs.append(("film", "method", "pbf + chebyshev 0.9", {"correction.chebyshev": 0.9}))
    runs.append(("film", "method", "pbf, denominator kept", {"correction.denominator": "first"}))
    runs.append(("film", "method", "pbf + chebyshev 0.9, denominator kept",
                 {"correction.chebyshev": 0.9, "correction.denominator": "first"}))
    runs.append(("film", "method", "pbf, linearized", {"correction.linearize": "true"}))
    runs.append(("film", "method", "pbf + chebyshev 0.9, linearized",
                 {"correction.chebyshev": 0.9, "correction.linearize": "true"}))
    runs.append(("film", "method", "pbf, linearized, orthomin",
                 {"correction.linearize": "true", "correction.linear_update": "orthomin",
                  "correction.linear_target": 1.0}))
    for frac in [0.25, 0.5, 0.9]:
        runs.append(("film", "dt / viscous limit", str(frac), {"time.dt": frac * FILM_LIMIT}))
    # Implicit viscosity has no viscous limit: dt up to 16x it (0.02, just
    # under the body-force limit 0.023).
    for frac in [0.9, 4, 16]:
        runs.append(("film", "implicit viscosity, dt / explicit limit", str(frac),
                     {"viscosity.method": "implicit", "time.dt": frac * FILM_LIMIT}))
    for layers in [10, 15, 20]:
        runs.append(("film", "resolution", f"{layers} layers", film_resolution(layers)))
    for preset in ["draft", "standard", "precise"]:
        runs.append(("film", "preset", preset, {"scene.accuracy": preset}))
    # --- column ----------------------------------------------------------
    for tol in ["1e-2", "1e-3", "5e-4", "1e-4"]:
        runs.append(("column", "tolerance", tol, {"correction.tolerance": tol}))
    for cap in [1, 3, 10]:
        runs.append(("column", "cap", str(cap),
                     {"correction.tolerance": "1e-4", "correction.max_iterations": cap}))
    runs.append(("column", "method", "gradient_shift", {"correction.method": "gradient_shift"}))
    runs.append(("column", "method", "pbf + chebyshev 0.9", {"correction.chebyshev": 0.9}))
    runs.append(("column", "method", "pbf, denominator kept", {"correction.denominator": "first"}))
    runs.append(("column", "method", "pbf + chebyshev 0.9, denominator kept",
                 {"correction.chebyshev": 0.9, "correction.denominator": "first"}))
    runs.append(("column", "method", "pbf, linearized", {"correction.linearize": "true"}))
    runs.append(("column", "method", "pbf + chebyshev 0.9, linearized",
                 {"correction.chebyshev": 0.9, "correction.linearize": "true"}))
    runs.append(("column", "method", "pbf, linearized, orthomin",
                 {"correction.linearize": "true", "correction.linear_update": "orthomin",
                  "correction.linear_target": 1.0}))
    for cfl in [0.1, 0.25, 0.5]:
        runs.append(("column", "cfl (adaptive)", str(cfl),
                     {"time.dt_policy": "adaptive", "time.cfl": cfl, "time.dt": 0.2}))
    for preset in ["draft", "standard", "precise"]:
        runs.append(("column", "preset", preset, {"scene.accuracy": preset}))
    # --- dam break ---------------------------------------------------------
    dam = {"time.end": 0.4}
    for tol in ["1e-2", "1e-3", "5e-4", "1e-4"]:
        runs.append(("dam_break", "tolerance", tol, {**dam, "correction.tolerance": tol}))
    for cap in [3, 10, 30]:
        runs.append(("dam_break", "cap", str(cap),
                     {**dam, "correction.tolerance": "1e-4", "correction.max_iterations": cap}))
    runs.append(("dam_break", "method", "gradient_shift",
                 {**dam, "correction.method": "gradient_shift", "correction.chebyshev": 0}))
    # The dam-break configs linearize with Orthomin updates, a round's target
    # at the tolerance, and a 1 % bound on the max error (and keep the
    # denominator where the correction is nonlinear). The Jacobi updates are
    # those of the configs before 122fb23.
    jacobi = {"correction.linear_update": "jacobi", "correction.linear_target": 0.7}
    runs.append(("dam_break", "method", "pbf, linearized, plain Jacobi",
                 {**dam, **jacobi, "correction.chebyshev": 0}))
    runs.append(("dam_break", "method", "pbf, linearized, Jacobi + chebyshev 0.98",
                 {**dam, **jacobi, "correction.chebyshev": 0.98}))
    runs.append(("dam_break", "method", "pbf, linearized, no max bound",
                 {**dam, "correction.max_tolerance": 0}))
    runs.append(("dam_break", "method", "pbf, linearized, 2 rounds, no max bound",
                 {**dam, "correction.max_tolerance": 0, "correction.linear_rounds": 2}))
    nonlinear = {"correction.linearize": "false", "correction.chebyshev": 0.98}
    runs.append(("dam_break", "method", "pbf + chebyshev 0.98, nonlinear, denominator kept",
                 {**dam, **nonlinear}))
    runs.append(("dam_break", "method",
                 "pbf + chebyshev 0.98, nonlinear, denominator kept, no max bound",
                 {**dam, **nonlinear, "correction.max_tolerance": 0}))
    runs.append(("dam_break", "method",
                 "pbf + chebyshev 0.98, nonlinear, denominator summed each time",
                 {**dam, **nonlinear, "correction.denominator": "each"}))
    for cfl in [0.1, 0.2, 0.3, 0.4, 0.5]:
        runs.append(("dam_break", "cfl", str(cfl), {**dam, "time.cfl": cfl}))
    for s in [0.1, 0.07, 0.05]:
        runs.append(("dam_break", "resolution", f"spacing {s}", {**dam, "scene.spacing": s}))
    for preset in ["draft", "standard", "precise"]:
        runs.append(("dam_break", "preset", preset, {**dam, "scene.accuracy": preset}))
    return runs


# The reference of the dam break: finer, tighter and with smaller steps than
# any point of the sweep.
DAM_REFERENCE = {"time.end": 0.4, "scene.spacing": 0.035, "correction.tolerance": "1e-4",
                 "time.cfl": 0.1, "correction.max_iterations": 1000,
                 "correction.linearize": "false", "correction.max_tolerance": 0}

CONFIGS = {"film": "configs/film.ini", "column": "configs/column.ini",
           "dam_break": "configs/dam_break_coarse.ini"}

NUM = r"([-+0-9.eE]+|nan|inf)"
PATTERNS = {
    "steps": r"done: (\d+) steps in ([0-9.]+) s",
    "worst_density_error": r"worst density error " + NUM,
    "iterations_per_step": r"mean iterations per step " + NUM,
    "mean_density_error": r"mean density error " + NUM,
    "peak_speed": r"peak speed " + NUM,
    "film_l2": r"film relative L2 error " + NUM,
    "front": r"surge front \(fluid below z = [0-9.]+\) at x = " + NUM,
}


def run_once(app, problem, overrides, threads, outdir):
    cmd = [app, os.path.join(ROOT, CONFIGS[problem]), "-q", "--overwrite",
           "--threads", str(threads), "--set", "output.snapshots=false",
           "--set", "output.diagnostics=false", "--set", f"output.dir={outdir}"]
    for k, v in overrides.items():
        cmd += ["--set", f"{k}={v}"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        return {"failed": f"exit {res.returncode}: {res.stderr.strip().splitlines()[-1:]}"}
    out = {}
    for key, pat in PATTERNS.items():
        m = re.search(pat, res.stdout)
        if not m:
            continue
        if key == "steps":
            out["steps"] = int(m.group(1))
            out["wall_s"] = float(m.group(2))
        else:
            out[key] = float(m.group(1))
    return out


def measure(app, problem, overrides, threads, repeats, outdir):
    results = [run_once(app, problem, overrides, threads, outdir) for _ in range(repeats)]
    failed = [r for r in results if "failed" in r]
    if failed:
        return failed[0]
    row = dict(results[0])
    row["wall_s"] = statistics.median(r["wall_s"] for r in results)
    return row


def error_of(problem, row, ref_front):
    """The problem's headline error (lower is better)."""
    if "failed" in row:
        return None
    if problem == "film":
        return row.get("film_l2")
    if problem == "column":
        return row.get("peak_speed")
    return abs(row["front"] - ref_front) if ref_front is not None else None


def pareto(points):
    """Indices of the points no other point beats in both time and error."""
    front = []
    for i, (t, e) in enumerate(points):
        if e is None:
            continue
        dominated = any(
            (t2 <= t and e2 <= e and (t2 < t or e2 < e))
            for j, (t2, e2) in enumerate(points) if j != i and e2 is not None)
        if not dominated:
            front.append(i)
    return front


ERROR_TEXT = {
    "film": "relative L2 error of the film profile",
    "column": "peak spurious speed (the exact answer is 0)",
    "dam_break": "|surge front - reference| at t = 0.4 s [m]",
}


def plot(problem, rows, errors, front, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    sweeps_seen = []
    for (sweep, label, row), err in zip(rows, errors):
        if err is None:
            continue
        if sweep not in sweeps_seen:
            sweeps_seen.append(sweep)
    markers = "osD^v<>ph*"
    for k, sweep in enumerate(sweeps_seen):
        xs = [r["wall_s"] for (s, _, r), e in zip(rows, errors) if s == sweep and e is not None]
        ys = [max(e, 1e-12) for (s, _, r), e in zip(rows, errors) if s == sweep and e is not None]
        ax.scatter(xs, ys, marker=markers[k % len(markers)], label=sweep, s=36)
        for (s, label, r), e in zip(rows, errors):
            if s == sweep and e is not None:
                ax.annotate(label, (r["wall_s"], max(e, 1e-12)), fontsize=6,
                            xytext=(3, 3), textcoords="offset points")
    fp = sorted((rows[i][2]["wall_s"], max(errors[i], 1e-12)) for i in front)
    if fp:
        ax.plot([p[0] for p in fp], [p[1] for p in fp], "k--", lw=1, label="Pareto front")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel(ERROR_TEXT[problem])
    ax.set_title(problem)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fmt(x, spec=".3g"):
    return "" if x is None else format(x, spec)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--app", default=os.path.join(ROOT, "build/release/glacier_sph"))
    ap.add_argument("--only", choices=sorted(CONFIGS), action="append")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="first point of each sweep only")
    ap.add_argument("--markdown", default=os.path.join(ROOT, "docs/tradeoff.md"))
    ap.add_argument("--img", default=os.path.join(ROOT, "docs/img/tradeoff"))
    ap.add_argument("--csv", default=os.path.join(ROOT, "docs/data/tradeoff.csv"))
    args = ap.parse_args()
    if not os.access(args.app, os.X_OK):
        sys.exit(f"tradeoff: {args.app} is not built (cmake --preset release && "
                 "cmake --build --preset release)")
    problems = args.only or ["film", "column", "dam_break"]
    todo = [r for r in sweeps() if r[0] in problems]
    if args.quick:
        seen, quick = set(), []
        for r in todo:
            if (r[0], r[1]) not in seen:
                seen.add((r[0], r[1]))
                quick.append(r)
        todo = quick
    os.makedirs(args.img, exist_ok=True)
    os.makedirs(os.path.dirname(args.csv), exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="tradeoff_")

    ref_front = None
    if "dam_break" in problems:
        print("dam_break reference run (spacing 0.035, tolerance 1e-4, CFL 0.1) ...", flush=True)
        ref = measure(args.app, "dam_break", DAM_REFERENCE, args.threads, 1, tmp)
        if "failed" in ref:
            sys.exit(f"tradeoff: the dam-break reference run failed: {ref['failed']}")
        ref_front = ref["front"]
        print(f"  front {ref_front:.4f} m in {ref['wall_s']:.1f} s", flush=True)

    by_problem = {p: [] for p in problems}
    for problem, sweep, label, overrides in todo:
        print(f"{problem:10s} {sweep:20s} {label:22s}", end=" ", flush=True)
        row = measure(args.app, problem, overrides, args.threads, args.repeats, tmp)
        row["overrides"] = " ".join(f"{k}={v}" for k, v in overrides.items())
        by_problem[problem].append((sweep, label, row))
        if "failed" in row:
            print("FAILED", row["failed"], flush=True)
        else:
            print(f"{row['wall_s']:8.2f} s  error {fmt(error_of(problem, row, ref_front))}",
                  flush=True)

    # What made these numbers: the executable's revision (as its --version
    # prints it), the machine and the day; wall times hold for them alone.
    version = subprocess.run([args.app, "--version"], capture_output=True, text=True,
                             check=False).stdout.strip() or "unknown"
    cpu = "unknown processor"
    try:
        with open("/proc/cpuinfo") as info:
            for line in info:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    made = "Made by %s on %d cores (%s), %s." % (
        version, os.cpu_count() or 0, cpu, time.strftime("%Y-%m-%d", time.gmtime()))

    with open(args.csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["problem", "sweep", "setting", "overrides", "wall_s", "steps",
                    "iterations_per_step", "error", "worst_density_error",
                    "mean_density_error", "peak_speed", "pareto", "failed"])
        md = [
            "# The speed/accuracy trade",
            "",
            "Generated by `scripts/tradeoff.py` (threads: %d, wall times: median of %d run%s); "
            "rerun it to remake this page, the plots in `docs/img/tradeoff/` and "
            "`docs/data/tradeoff.csv`. Each problem has a known answer; each point is one "
            "setting changed from the problem's shipped config (`configs/film.ini`, "
            "`configs/column.ini`, `configs/dam_break_coarse.ini` to t = 0.4 s). A point on "
            "the **Pareto front** (marked ✔) is one no other point beats in both wall time and "
            "error. The reading of these results, and the presets chosen from them, are in "
            "`docs/performance.md`." % (args.threads, args.repeats, "" if args.repeats == 1 else "s"),
            "",
            made,
            "",
        ]
        if ref_front is not None:
            md += ["The dam-break reference: spacing 0.035 m, tolerance 1e-4, CFL 0.1; its "
                   f"surge front at t = 0.4 s is at x = {ref_front:.4f} m.", ""]
        for problem in problems:
            rows = by_problem[problem]
            errors = [error_of(problem, r, ref_front) for _, _, r in rows]
            front = pareto([(r.get("wall_s", 0), e) for (_, _, r), e in zip(rows, errors)])
            img = os.path.join(args.img, f"{problem}.png")
            if any(e is not None for e in errors):
                plot(problem, rows, errors, front, img)
            md += [f"## {problem}", "", f"Error: {ERROR_TEXT[problem]}.", "",
                   f"![{problem}](img/tradeoff/{problem}.png)", "",
                   "| sweep | setting | wall [s] | steps | iterations/step | error | "
                   "max density error | mean density error | Pareto |",
                   "|---|---|---|---|---|---|---|---|---|"]
            for k, ((sweep, label, row), err) in enumerate(zip(rows, errors)):
                on = k in front
                w.writerow([problem, sweep, label, row["overrides"], row.get("wall_s"),
                            row.get("steps"), row.get("iterations_per_step"), err,
                            row.get("worst_density_error"), row.get("mean_density_error"),
                            row.get("peak_speed"), int(on), row.get("failed", "")])
                if "failed" in row:
                    md.append(f"| {sweep} | {label} | – | – | – | failed: {row['failed']} | | | |")
                    continue
                md.append(
                    f"| {sweep} | {label} | {fmt(row['wall_s'])} | {row['steps']} | "
                    f"{fmt(row.get('iterations_per_step'))} | {fmt(err)} | "
                    f"{fmt(row.get('worst_density_error'))} | "
                    f"{fmt(row.get('mean_density_error'))} | {'✔' if on else ''} |")
            md.append("")
    with open(args.markdown, "w") as f:
        f.write("\n".join(md))
    print(f"wrote {args.markdown}, {args.csv} and the plots in {args.img}")


if __name__ == "__main__":
    main()
