#!/usr/bin/env python3
"""The seed scene's six observations, each a number against its threshold.

    python scripts/seed_observations.py out/obstacle_slope_full [--x 10,40]
        [--steady-from 1000] [--grounded-from 200] [--times 2000,4000]
        [--track-from T] [--require] [--json FILE]

From an obstacle-slope run's snapshots (docs/seed_scene.md, "The six
observations"): 1 the steady speed in an x-band, 2 subcritical and grounded, 3 the
break-up beside the pillar, 4 the lee filling, 5 re-merging downstream (with
tracked particle ids), 6 the bed round the pillar. Prints a Markdown table;
with --require exits 1 when an observation does not hold. The reduced scene's
test passes its own band and times.
"""
import argparse
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from glacier_tools import read_snapshot, snapshot_files  # noqa: E402
from glacier_tools import observations as ob  # noqa: E402
from glacier_tools.seed import SlopeGeometry  # noqa: E402


# The inlet's ice: the fed layers and the first spacings of the block below them.
INLET_X = 6.0


def nearest(snaps, t):
    best = min(snaps, key=lambda s: abs(s.time - t))
    return best


def fmt(v, digits=2):
    if isinstance(v, float) and math.isnan(v):
        return "—"
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def observe(folder, w: ob.Window, prefix="snapshot", track_from=None):
    snaps = [read_snapshot(p) for p in snapshot_files(folder, prefix)]
    if not snaps:
        raise ValueError(f"{folder}: no snapshots named {prefix}_NNNNNN.h5")
    g = SlopeGeometry.from_snapshot(snaps[0])
    rows = []
    steady = [s for s in snaps if s.time >= w.steady_from - 1e-9]
    speeds = [ob.down_slope_speed(s, w) for s in steady]
    ok = bool(steady) and all(0.75 <= u <= 1.25 for u in speeds)  # nan (no ice) fails
    seen = [u for u in speeds if not math.isnan(u)]
    rng = f"{min(seen):.2f}–{max(seen):.2f}" if seen else "no ice"
    rows.append(("1 steady speed", f"mean u_x in x ∈ [{w.x_lo:g}, {w.x_hi:g}) within 0.75–1.25 U "
                 f"from t = {w.steady_from:g}", f"{rng} at {len(steady)} snapshots", ok,
                 {"snapshots": len(steady), "speed_min": min(seen, default=math.nan),
                  "speed_max": max(seen, default=math.nan)}))
    frs = [f for f in (ob.froude(s, g, w) for s in snaps) if not math.isnan(f)]
    fr = max(frs, default=float("nan"))  # snapshots with no ice in the band have none
    late = [s for s in snaps if s.time >= w.grounded_from - 1e-9]
    high = max((ob.highest_above_bed(s, g) for s in late), default=0.0)
    rows.append(("2 subcritical and grounded",
                 f"Froude < 0.5 throughout; no ice above 2H after t = {w.grounded_from:g}",
                 f"Froude ≤ {fmt(fr)}; highest {high:.2f} H", fr < 0.5 and high <= 2.0,
                 {"froude_max": fr, "highest_h": high}))
    mid, end = nearest(snaps, w.t_mid), nearest(snaps, w.t_end)
    b = ob.break_up(mid, g)
    rows.append(("3 break-up", f"≥ 0.5 of the ice within 3 s of the pillar fluid or in "
                 f"clusters < 50 at t = {mid.time:g}", fmt(b), b >= 0.5,
                 {"time": mid.time, "broken": b}))
    lee = [ob.lee_ratio(s, g) for s in (mid, end)]
    # What the shadow's ice is at the end view: how fluid, how fast against upstream.
    li = ob.lee_ice(end, g)
    rows.append(("4 the lee fills", "lee over upstream ice per bed area ≥ 0.8 at "
                 f"t = {mid.time:g} and {end.time:g}",
                 " / ".join(fmt(v) for v in lee) + f" (its ice at t = {end.time:g}: "
                 f"{fmt(li['fluid'])} fluid, {fmt(li['speed'])} U against "
                 f"{fmt(li['speed_ahead'])} upstream)",
                 all(v >= 0.8 for v in lee),
                 {"times": [mid.time, end.time], "lee": lee, "lee_fluid": li["fluid"],
                  "lee_speed": li["speed"], "upstream_speed": li["speed_ahead"]}))
    rm = ob.re_merging(end, g)
    start = mid if track_from is None else nearest(snaps, track_from)
    rf = ob.re_formed(start, end, g)
    rows.append(("5 re-merging", f"20–40 s past the pillar at t = {end.time:g}: largest cluster "
                 "≥ 0.6, fluid ≤ 0.2; broken ice tracked from t = "
                 f"{start.time:g} there in large clusters",
                 f"largest {fmt(rm['largest_share'])}, fluid {fmt(rm['fluid'])}; "
                 f"{rf['arrived']} of {rf['tracked']} tracked arrived, {fmt(rf['in_large'])} "
                 "in large clusters",
                 rm["largest_share"] >= 0.6 and rm["fluid"] <= 0.2 and rf["arrived"] > 0
                 and rf["in_large"] >= 0.5,
                 {"time": end.time, "track_from": start.time, **rm, **rf}))
    bed = ob.bed_cover(end, g)
    rows.append(("6 the bed", f"at t = {end.time:g}, within 6 s of the pillar: covered, fluid "
                 "fraction ≥ 2 × elsewhere",
                 f"cover {fmt(bed['cover'])}, fluid {fmt(bed['near'])} against "
                 f"{fmt(bed['elsewhere'])}",
                 bed["cover"] >= 0.5 and bed["near"] >= 2 * bed["elsewhere"],
                 {"time": end.time, **bed}))
    inlet = max((ob.inlet_fluid(s, INLET_X) for s in steady), default=float("nan"))
    return rows, inlet


def add_window_arguments(ap, x="10,40", steady_from=1000.0, grounded_from=200.0,
                         times="2000,4000", track_from=None):
    """The options that place the measures (the full run's window by default)."""
    ap.add_argument("--x", default=x, help="the steady-speed band in x: LO,HI")
    ap.add_argument("--steady-from", type=float, default=steady_from)
    ap.add_argument("--grounded-from", type=float, default=grounded_from)
    ap.add_argument("--times", default=times, help="the two view times: MID,END")
    ap.add_argument("--track-from", type=float, default=track_from,
                    help="the time whose broken ice observation 5 tracks to END (default: "
                    "MID; ice at U passes the band 20-40 spacings past the pillar within "
                    "about 40 time units)")


def window(a) -> ob.Window:
    """The window the parsed options name."""
    lo, hi = (float(v) for v in a.x.split(","))
    t_mid, t_end = (float(v) for v in a.times.split(","))
    return ob.Window(lo, hi, a.steady_from, a.grounded_from, t_mid, t_end)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    add_window_arguments(ap)
    ap.add_argument("--prefix", default="snapshot")
    ap.add_argument("--require", action="store_true", help="exit 1 unless every one holds")
    ap.add_argument("--json", metavar="FILE", help="also write each observation's numbers "
                    "(and the inlet's fluid fraction) to FILE as JSON")
    a = ap.parse_args(argv)
    w = window(a)
    try:
        rows, inlet = observe(a.folder, w, a.prefix, a.track_from)
    except ValueError as e:
        print(f"seed_observations.py: {e}", file=sys.stderr)
        return 2
    print("| observation | threshold | measured | holds |")
    print("| --- | --- | --- | --- |")
    for name, thr, meas, ok, _ in rows:
        print(f"| {name} | {thr} | {meas} | {'yes' if ok else 'no'} |")
    held = sum(1 for r in rows if r[3])
    print(f"\n{held} of {len(rows)} hold")
    print(f"inlet (ice at x < {INLET_X:g} s): fluid fraction at most {fmt(inlet)} at the "
          f"snapshots from t = {w.steady_from:g}")
    if a.json:
        def clean(v):  # JSON has no NaN: a measure with no ice to measure is null
            if isinstance(v, float) and math.isnan(v):
                return None
            if isinstance(v, list):
                return [clean(x) for x in v]
            return v
        doc = {"folder": a.folder, "window": vars(w), "held": held,
               "inlet_fluid_max": clean(inlet),
               "observations": [{"n": i + 1, "name": r[0], "holds": bool(r[3]),
                                 **{k: clean(v) for k, v in r[4].items()}}
                                for i, r in enumerate(rows)]}
        with open(a.json, "w") as f:
            json.dump(doc, f, indent=1)
    return 0 if (held == len(rows) or not a.require) else 1


if __name__ == "__main__":
    sys.exit(main())
