"""The seed scene's observations as numbers with thresholds (docs/seed_scene.md,
"The six observations"): what a glacier-like run past the pillar must show.

Each measure is computed from snapshots alone (positions, velocities, cluster
ids, particle ids and the stored configuration and gravity). The thresholds are
our reading of the paper's Fig. 3-5.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .seed import SlopeGeometry


@dataclass
class Window:
    """Where and when the measures look: the steady-speed band in x, the time
    the flow should be steady from, the grounding time, and the two times of
    the paper's top views."""
    x_lo: float = 10.0
    x_hi: float = 40.0
    steady_from: float = 1000.0
    grounded_from: float = 200.0
    t_mid: float = 2000.0
    t_end: float = 4000.0


def down_slope_speed(snap, w: Window) -> float:
    """Mean down-slope velocity of the ice in x in [x_lo, x_hi) (nan if none)."""
    ice = snap.fluid
    x = snap["position"][:, 0]
    m = ice & (x >= w.x_lo) & (x < w.x_hi)
    return float(snap["velocity"][m, 0].mean()) if m.any() else float("nan")


def froude(snap, g: SlopeGeometry, w: Window) -> float:
    """The band's Froude number: its mean speed over sqrt(g_n H)."""
    if snap.gravity is None:
        raise ValueError(f"{snap.path}: the snapshot records no gravity (written by an older "
                         "glacier_sph); rerun to measure the Froude number")
    gn = abs(float(snap.gravity[2]))
    u = down_slope_speed(snap, w)
    return abs(u) / np.sqrt(gn * g.ice_thickness) if gn > 0 else float("inf")


def highest_above_bed(snap, g: SlopeGeometry) -> float:
    """The highest ice centre above the bed, in units of the ice thickness H."""
    ice = snap.fluid
    if not ice.any():
        return 0.0
    return float(snap["position"][ice, 2].max() / g.ice_thickness)


def _pillar_distance(snap, g: SlopeGeometry):
    pos = snap["position"]
    return np.hypot(pos[:, 0] - g.pillar_x, g.dy(pos[:, 1])) - g.pillar_radius


def _cluster_sizes(snap):
    cid = snap["cluster_id"].astype(np.int64)
    size = np.zeros(len(cid), dtype=np.int64)
    member = cid >= 0
    if member.any():
        counts = np.bincount(cid[member])
        size[member] = counts[cid[member]]
    return size


def break_up(snap, g: SlopeGeometry, within: float = 3.0, small: int = 50) -> float:
    """Share of the ice within `within` spacings of the pillar's surface that is
    fluid or in clusters of fewer than `small` particles (observation 3)."""
    near = snap.fluid & (_pillar_distance(snap, g) < within * g.spacing)
    if not near.any():
        return float("nan")
    return float((_cluster_sizes(snap)[near] < small).mean())


def _lee_bands(snap, g: SlopeGeometry, behind, ahead):
    """The ice in the pillar's shadow (its width plus a spacing each side, from
    behind[0] to behind[1] spacings past it) and in the same band ahead[0]-ahead[1]
    spacings upstream of it, as masks."""
    ice = snap.fluid
    pos = snap["position"]
    half = g.pillar_radius + g.spacing
    across = np.abs(g.dy(pos[:, 1])) < half
    lo = g.pillar_x + g.pillar_radius
    up = g.pillar_x - g.pillar_radius
    s = g.spacing
    lee = ice & across & (pos[:, 0] >= lo + behind[0] * s) & (pos[:, 0] < lo + behind[1] * s)
    front = ice & across & (pos[:, 0] >= up - ahead[1] * s) & (pos[:, 0] < up - ahead[0] * s)
    return lee, front


def lee_ratio(snap, g: SlopeGeometry, behind=(1.0, 13.0), ahead=(8.0, 20.0)) -> float:
    """Ice per bed area in the pillar's shadow over the same band upstream of
    it (observation 4; the bands: _lee_bands)."""
    lee, front = _lee_bands(snap, g, behind, ahead)
    s = g.spacing
    n_front = front.sum() / ((ahead[1] - ahead[0]) * s)
    n_lee = lee.sum() / ((behind[1] - behind[0]) * s)
    return float(n_lee / n_front) if n_front > 0 else float("nan")


def lee_ice(snap, g: SlopeGeometry, behind=(1.0, 13.0), ahead=(8.0, 20.0)) -> dict:
    """What the shadow's ice is: its fluid fraction and its mean down-slope
    speed, and the upstream band's speed (nan where a band is empty)."""
    lee, front = _lee_bands(snap, g, behind, ahead)
    u = snap["velocity"][:, 0]
    fluid = snap["cluster_id"] < 0
    nan = float("nan")
    return {"fluid": float(fluid[lee].mean()) if lee.any() else nan,
            "speed": float(u[lee].mean()) if lee.any() else nan,
            "speed_ahead": float(u[front].mean()) if front.any() else nan}


def re_merging(snap, g: SlopeGeometry, band=(20.0, 40.0)) -> dict:
    """In the band `band` spacings past the pillar: the share of its ice in
    its largest cluster, and its fluid fraction (observation 5)."""
    ice = snap.fluid
    x = snap["position"][:, 0]
    lo = g.pillar_x + g.pillar_radius + band[0] * g.spacing
    hi = g.pillar_x + g.pillar_radius + band[1] * g.spacing
    m = ice & (x >= lo) & (x < hi)
    n = int(m.sum())
    if n == 0:
        return {"ice": 0, "largest_share": float("nan"), "fluid": float("nan")}
    cid = snap["cluster_id"].astype(np.int64)[m]
    members = cid[cid >= 0]
    largest = np.bincount(members).max() if len(members) else 0
    return {"ice": n, "largest_share": float(largest / n), "fluid": float(1 - len(members) / n)}


def re_formed(mid, end, g: SlopeGeometry, within: float = 3.0, small: int = 50,
              band=(20.0, 40.0), large: int = 50) -> dict:
    """Particle ids that were fluid or in small clusters beside the pillar at
    the middle time: how many are in the re-merging band at the end, and the
    share of those in large clusters (observation 5, re-formed ice)."""
    near = mid.fluid & (_pillar_distance(mid, g) < within * g.spacing)
    broken = set(mid["id"][near & (_cluster_sizes(mid) < small)].tolist())
    x = end["position"][:, 0]
    lo = g.pillar_x + g.pillar_radius + band[0] * g.spacing
    hi = g.pillar_x + g.pillar_radius + band[1] * g.spacing
    there = end.fluid & (x >= lo) & (x < hi) & np.isin(end["id"], list(broken))
    n = int(there.sum())
    big = int((there & (_cluster_sizes(end) >= large)).sum())
    return {"tracked": len(broken), "arrived": n,
            "in_large": float(big / n) if n else float("nan")}


def bed_cover(snap, g: SlopeGeometry, within: float = 6.0) -> dict:
    """The bed layer (ice centres below one spacing) within `within` spacings
    of the pillar: its cover (particles per bed site of the ring) and its
    fluid fraction against the bed layer's elsewhere (observation 6)."""
    ice = snap.fluid
    pos = snap["position"]
    bottom = ice & (pos[:, 2] < g.spacing)
    fluid = snap["cluster_id"] < 0
    d = _pillar_distance(snap, g)
    ring = bottom & (d >= 0) & (d < within * g.spacing)
    rest = bottom & ~ring
    ring_area = np.pi * ((g.pillar_radius + within * g.spacing) ** 2 - g.pillar_radius ** 2)
    cover = float(ring.sum() * g.spacing ** 2 / ring_area)

    def frac(m):
        return float((m & fluid).sum() / m.sum()) if m.any() else float("nan")

    return {"cover": cover, "near": frac(ring), "elsewhere": frac(rest)}


def inlet_fluid(snap, x_hi: float) -> float:
    """The fluid fraction of the ice at x < x_hi: the fed ice should join the
    body it feeds, not decay into fluid (docs/seed_scene.md)."""
    ice = snap.fluid & (snap["position"][:, 0] < x_hi)
    if not ice.any():
        return float("nan")
    return float((snap["cluster_id"][ice] < 0).mean())
