#!/usr/bin/env python3
"""glacier_sph side by side with the reference code on the comparison scene.

The speed targets of docs/performance.md are set against a widely used
open-source incompressible SPH code, SPlisHSPlasH, measured elsewhere. This
script runs that code (its Python wheel, `pysplishsplash`) on this machine,
alternated with glacier_bench in every repeat, so the two are compared as
ratios measured side by side:

* the dam break of configs/dam_break.ini: a 1 m cube of water, 39^3 = 59 319
  particles at spacing 0.025 m (particle radius 0.0125 m), in a corner of a
  4 m x 3 m x 1.5 m tank whose walls are sampled with boundary particles
  (Akinci et al. 2012), g = 9.81 m/s^2, the reference's standard viscosity
  0.01 m^2/s, its divergence-free solver (DFSPH) at a mean density error of
  0.05 %, its CFL step (at most 0.005 s), to t = 1 s;
* the neighbour search alone: a 40^3 = 64 000-particle lattice (about 30
  neighbours within the support), one full search (CompactNSearch's
  find_neighbors, which bins and queries) timed, against
  `glacier_bench neighbors`.

Throughput is fluid particle-steps per second, as in glacier_bench; the step
counts differ (each code's own CFL rule), so the wall time to t = 1 s is
given too.

Set-up (not part of the project's requirements; about 6 MB):

    python3 -m venv .venv-ref
    .venv-ref/bin/pip install pysplishsplash==2.19.0
    .venv-ref/bin/python scripts/reference_compare.py --repeats 3

On Debian 12 the wheel's bundled libGLdispatch clashes with the system's
libGLX and the import crashes; the script therefore runs the reference with
the system's libGLdispatch preloaded where it exists (--no-preload turns
that off). The reference runs in a child process per run, since its OpenMP
thread count is fixed at start-up.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SYSTEM_GLDISPATCH = Path("/lib/x86_64-linux-gnu/libGLdispatch.so.0")

# A unit cube centred at the origin; the reference scales and moves it into
# the tank (its walls are sampled from the triangles).
UNIT_BOX_OBJ = """\
v -0.5 -0.5 -0.5
v 0.5 -0.5 -0.5
v 0.5 0.5 -0.5
v -0.5 0.5 -0.5
v -0.5 -0.5 0.5
v 0.5 -0.5 0.5
v 0.5 0.5 0.5
v -0.5 0.5 0.5
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 4 7 3
f 4 8 7
f 1 5 8
f 1 8 4
f 2 3 7
f 2 7 6
"""


def dam_break_scene(box: Path, spacing: float, cfl: float) -> dict:
    """The reference's scene for configs/dam_break.ini (y up there, z up here)."""
    r = spacing / 2
    return {
        "Configuration": {
            "particleRadius": r,
            "simulationMethod": 4,  # DFSPH
            "gravitation": [0, -9.81, 0],
            "timeStepSize": 0.005,
            "cflMethod": 1,
            "cflFactor": cfl,
            "cflMaxTimeStepSize": 0.005,
            "boundaryHandlingMethod": 0,  # boundary particles (Akinci et al. 2012)
            "DFSPH": {
                "minIterations": 2,
                "maxIterations": 100,
                "maxError": 0.05,  # per cent, on the mean density error
                "maxIterationsV": 100,
                "maxErrorV": 0.1,
                "enableDivergenceSolver": True,
            },
        },
        "Materials": [
            {
                "id": "Fluid",
                "density0": 1000,
                "viscosityMethod": 1,
                "Standard viscosity": {"viscosity": 0.01},
            }
        ],
        # Tank: x in [-2, 2], y (up) in [0, 3], z in [-0.75, 0.75].
        "RigidBodies": [
            {
                "geometryFile": str(box),
                "translation": [0, 1.5, 0],
                "scale": [4, 3, 1.5],
                "isDynamic": False,
                "isWall": True,
            }
        ],
        # The cube in a corner, a particle spacing off the walls.
        "FluidBlocks": [
            {
                "denseMode": 0,
                "start": [-2 + spacing, spacing, -0.75 + spacing],
                "end": [-1 + spacing, 1 + spacing, 0.25 + spacing],
            }
        ],
    }


def search_scene(spacing: float) -> dict:
    """A 40^3 lattice of fluid alone, for the neighbour search."""
    return {
        "Configuration": {
            "particleRadius": spacing / 2,
            "simulationMethod": 4,
            "gravitation": [0, 0, 0],
            "timeStepSize": 1e-4,
            "cflMethod": 0,
            "boundaryHandlingMethod": 0,
        },
        "Materials": [{"id": "Fluid", "density0": 1000}],
        "FluidBlocks": [
            {"denseMode": 0, "start": [0, 0, 0], "end": [41 * spacing - 1e-9] * 3}
        ],
    }


def write_scenes(workdir: Path, cfl: float) -> dict[str, Path]:
    """Writes the box and the two scenes into workdir; returns the scenes' paths."""
    workdir.mkdir(parents=True, exist_ok=True)
    box = workdir / "unit_box.obj"
    box.write_text(UNIT_BOX_OBJ)
    spacing = 0.025
    paths = {"dam": workdir / "dam.json", "search": workdir / "search.json"}
    paths["dam"].write_text(json.dumps(dam_break_scene(box, spacing, cfl), indent=1))
    paths["search"].write_text(json.dumps(search_scene(spacing), indent=1))
    return paths


def child(kind: str, end: float, cfl: float, workdir: Path) -> dict:
    """One reference run in this process (OMP_NUM_THREADS set by the parent)."""
    import pysplishsplash as sph  # noqa: PLC0415 (only the child imports it)

    path = write_scenes(workdir, cfl)[kind]
    stop = end if kind == "dam" else 1e-4
    base = sph.Exec.SimulatorBase()
    args = ["reference", "--no-gui", "--no-cache", "--no-initial-pause"]
    args += ["--stopAt", str(stop), "--output-dir", str(workdir / "out"), str(path)]
    base.init(args, "reference")
    state: dict = {"steps": 0, "first": None, "last": None, "search": []}

    def after_step() -> None:
        now = time.perf_counter()
        state["steps"] += 1
        if state["first"] is None:
            state["first"] = now
        state["last"] = now
        sim = sph.Simulation.getCurrent()
        state["particles"] = sim.getFluidModel(0).numActiveParticles()
        state["time"] = sph.TimeManager.getCurrent().getTime()
        if kind == "search" and not state["search"]:
            sim.performNeighborhoodSearchSort()
            for _ in range(7):
                t0 = time.perf_counter()
                sim.performNeighborhoodSearch()
                state["search"].append(time.perf_counter() - t0)
            n = state["particles"]
            state["neighbours"] = sum(sim.numberOfNeighbors(0, 0, i) for i in range(n)) / n

    base.setTimeStepCB(after_step)
    base.run()  # the simulation is torn down at its end: read nothing from it after
    n = state["particles"]
    out = {"particles": n, "steps": state["steps"]}
    if kind == "dam":
        # Timed from the end of the first step: the set-up (wall sampling) and
        # the first step's allocations are left out, as glacier_bench leaves
        # out the scene's construction.
        wall = state["last"] - state["first"]
        out.update(
            wall_s=wall,
            rate=n * (state["steps"] - 1) / wall,
            sim_time=state["time"],
        )
    else:
        out.update(
            us_per_particle=statistics.median(state["search"]) / n * 1e6,
            neighbours=state["neighbours"],
        )
    return out


def run_reference(kind: str, threads: int, end: float, cfl: float, preload: bool) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    if preload and SYSTEM_GLDISPATCH.exists():
        env["LD_PRELOAD"] = str(SYSTEM_GLDISPATCH)
    with tempfile.TemporaryDirectory(prefix="reference_") as tmp:
        cmd = [sys.executable, __file__, "--child", kind, "--end", str(end), "--workdir", tmp]
        cmd += ["--reference-cfl", str(cfl)]
        res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
        if res.returncode != 0:
            sys.exit(
                f"reference_compare.py: the reference's {kind} run failed "
                f"(exit {res.returncode}):\n{res.stderr[-2000:]}{res.stdout[-2000:]}"
            )
        return json.loads(res.stdout.strip().splitlines()[-1])


def run_ours(bench: Path, kind: str, threads: int, end: float, sets: list[str]) -> dict:
    with tempfile.TemporaryDirectory(prefix="glacier_") as tmp:
        table = Path(tmp) / "run.csv"
        cmd = [str(bench), "--threads", str(threads), "--repeats", "1", "--csv", str(table)]
        if kind == "dam":
            cmd += ["scene", str(ROOT / "configs/dam_break.ini"), "--end", str(end)]
            for kv in sets:
                cmd += ["--set", kv]
        else:
            cmd += ["neighbors", "--particles", "64000", "--neighbours", "30"]
        subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
        with table.open() as f:
            row = next(csv.DictReader(f))
    if kind == "dam":
        return {
            "particles": int(row["fluid"]),
            "steps": int(row["steps"]),
            "wall_s": float(row["wall_s"]),
            "rate": float(row["fluid_particle_steps_per_s"]),
            "sim_time": float(row["sim_time"]),
        }
    return {
        "particles": int(row["particles"]),
        "us_per_particle": float(row["total_us_per_particle"]),
        "neighbours": float(row["mean_neighbours"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--tests", nargs="+", choices=["dam", "search"], default=["dam", "search"])
    ap.add_argument("--end", type=float, default=1.0, help="simulated time of the dam break (s)")
    ap.add_argument("--reference-cfl", type=float, default=1.0,
                    help="the reference's CFL factor (its scene's own: 1)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="passed to glacier_bench scene, e.g. time.cfl=0.265")
    ap.add_argument("--bench", type=Path, default=ROOT / "build/release/glacier_bench")
    ap.add_argument("--csv", type=Path, help="write one row per run to this file")
    ap.add_argument("--no-preload", action="store_true", help="do not preload libGLdispatch")
    ap.add_argument("--write-scenes", type=Path, metavar="DIR",
                    help="only write the reference's scenes (JSON) and box (OBJ) into DIR")
    ap.add_argument("--child", choices=["dam", "search"], help=argparse.SUPPRESS)
    ap.add_argument("--workdir", type=Path, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(child(a.child, a.end, a.reference_cfl, a.workdir)))
        return
    if a.write_scenes:
        for path in write_scenes(a.write_scenes, a.reference_cfl).values():
            print(path)
        return
    if not a.bench.exists():
        sys.exit(f"reference_compare.py: {a.bench} not found; build the release preset first")
    rows = []
    for rep in range(a.repeats):
        for th in a.threads:
            for kind in a.tests:
                for code in ("reference", "glacier_sph"):
                    if code == "reference":
                        r = run_reference(kind, th, a.end, a.reference_cfl, not a.no_preload)
                    else:
                        r = run_ours(a.bench, kind, th, a.end, a.set)
                    r.update(code=code, test=kind, repeat=rep, threads=th)
                    rows.append(r)
                    what = (
                        f"{r['steps']} steps, {r['wall_s']:.1f} s, {r['rate']:.3g} /s"
                        if kind == "dam"
                        else f"{r['us_per_particle']:.3f} us/particle, {r['neighbours']:.1f} nbrs"
                    )
                    print(f"repeat {rep} threads {th} {kind:6s} {code:11s} {what}", flush=True)
    if a.csv:
        keys = ["code", "test", "repeat", "threads", "particles", "steps", "sim_time", "wall_s",
                "rate", "us_per_particle", "neighbours"]
        with a.csv.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            for r in rows:
                w.writerow({k: r.get(k, "") for k in keys})

    def pick(code: str, test: str, th: int, key: str) -> list[float]:
        return [r[key] for r in rows if (r["code"], r["test"], r["threads"]) == (code, test, th)]

    print(f"\nmedians of {a.repeats} repeats (ratio: the median of the paired ratios)")
    print(f"{'measure':34s} {'threads':>7s} {'reference':>10s} {'glacier':>10s} {'ratio':>7s}")
    for th in a.threads:
        for test, key, label in (
            ("dam", "rate", "dam break, fluid particle-steps/s"),
            ("dam", "wall_s", "dam break, wall time (s)"),
            ("dam", "steps", "dam break, steps"),
            ("search", "us_per_particle", "search, us per particle"),
        ):
            ref, ours = pick("reference", test, th, key), pick("glacier_sph", test, th, key)
            if not ref:
                continue
            ratio = statistics.median(o / r for o, r in zip(ours, ref))
            print(f"{label:34s} {th:7d} {statistics.median(ref):10.4g} "
                  f"{statistics.median(ours):10.4g} {ratio:7.3f}")


if __name__ == "__main__":
    main()
