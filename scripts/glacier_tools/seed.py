"""The obstacle-slope scene (configs/obstacle_slope.ini) seen from its snapshots:
the paper's views and the measures that test its observations.

Everything is read from the snapshot itself: the geometry (slope angle, pillar
position and size, ice thickness) comes from the resolved configuration every
snapshot stores.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GOLDEN = 0.6180339887498949


@dataclass
class SlopeGeometry:
    angle_deg: float
    spacing: float
    length: float  # bed length along x
    width: float  # bed width across y
    periodic_y: bool
    pillar: bool
    pillar_x: float
    pillar_y: float
    pillar_radius: float  # half the diameter (cylinder) or the side (square)
    ice_thickness: float

    @classmethod
    def from_snapshot(cls, snap) -> "SlopeGeometry":
        c = snap.settings()
        if c.get("scene.type") != "obstacle_slope":
            raise ValueError(f"{snap.path}: scene.type is {c.get('scene.type')!r}, "
                             "not obstacle_slope")
        s = float(c["scene.spacing"])
        return cls(angle_deg=float(c["slope.angle"]), spacing=s,
                   length=int(c["slope.length"]) * s, width=int(c["slope.width"]) * s,
                   periodic_y=c["slope.periodic_y"].lower() == "true",
                   pillar=c["pillar.enabled"].lower() == "true",
                   pillar_x=float(c["pillar.x"]), pillar_y=float(c["pillar.y"]),
                   pillar_radius=0.5 * float(c["pillar.size"]),
                   ice_thickness=int(c["ice.layers"]) * s)

    def dy(self, y):
        """Signed distance across the slope from the pillar axis (minimum image)."""
        d = np.asarray(y) - self.pillar_y
        if self.periodic_y:
            d = d - self.width * np.round(d / self.width)
        return d

    def to_lab(self, pos):
        """Slope frame (x down the slope, z normal to the bed) to the lab frame
        (X horizontal, Z up), the bed's top end at the origin."""
        a = np.radians(self.angle_deg)
        x, z = pos[:, 0], pos[:, 2]
        return x * np.cos(a) + z * np.sin(a), -x * np.sin(a) + z * np.cos(a)


def cluster_keys(snap) -> np.ndarray:
    """Per particle: the smallest particle id of its cluster, or -1 for fluid and
    solid particles. The key persists from one snapshot to the next as long as
    that particle stays in its cluster, so colours keyed on it are stable."""
    cid = snap["cluster_id"].astype(np.int64)
    ids = snap["id"].astype(np.int64)
    keys = np.full(len(cid), -1, dtype=np.int64)
    member = cid >= 0
    if member.any():
        n = int(cid[member].max()) + 1
        lowest = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
        np.minimum.at(lowest, cid[member], ids[member])
        keys[member] = lowest[cid[member]]
    return keys


def key_hue(keys) -> np.ndarray:
    """A hue in [0, 1) per cluster key, spread by the golden ratio."""
    return np.mod(np.asarray(keys, dtype=np.float64) * GOLDEN, 1.0)


@dataclass
class Bands:
    """x-bands upstream of the pillar, beside it, in its wake (downstream) and
    beyond the wake to the end of the bed (far_downstream)."""
    edges: dict

    @classmethod
    def around_pillar(cls, g: SlopeGeometry, margin: float = 2.0, reach: float = 15.0):
        r = g.pillar_radius + margin * g.spacing
        up = (max(0.0, g.pillar_x - r - reach), g.pillar_x - r)
        beside = (g.pillar_x - r, g.pillar_x + r)
        down = (g.pillar_x + r, min(g.length, g.pillar_x + r + reach))
        far = (down[1], g.length)
        return cls(edges={"upstream": up, "beside": beside, "downstream": down,
                          "far_downstream": far})


def band_measures(snap, g: SlopeGeometry, bands: Bands) -> dict:
    """Per band, over the ice particles in it: their number; the clusters with
    members there; the mean cluster size counted within the band (its members
    in the band; a cluster that spans the band counts only its part in it);
    the share of the band's ice held by the biggest such piece; and the fluid
    fraction (ice in no cluster). Large clusters breaking up show as more,
    smaller pieces, a smaller biggest share and more fluid."""
    ice = snap.fluid
    x = snap["position"][:, 0]
    cid = snap["cluster_id"].astype(np.int64)
    out = {}
    for name, (lo, hi) in bands.edges.items():
        m = ice & (x >= lo) & (x < hi)
        n = int(m.sum())
        members = cid[m & (cid >= 0)]
        _, local = np.unique(members, return_counts=True)
        out[name] = {
            "ice": n,
            "clusters": int(len(local)),
            "mean_cluster_size": float(local.mean()) if len(local) else 0.0,
            "biggest_share": float(local.max() / n) if len(local) else 0.0,
            "fluid_fraction": float(1 - len(members) / n) if n else float("nan"),
        }
    return out


def bed_fluid_fraction(snap, g: SlopeGeometry, near: float = 4.0) -> dict:
    """Fluid fraction of the lowest ice layer (centres below one spacing above
    the bed) within `near` spacings of the pillar's surface, and elsewhere
    within the same x-range of the slope (x from the pillar's upstream edge
    minus `near` to the end of the bed)."""
    ice = snap.fluid
    pos = snap["position"]
    bottom = ice & (pos[:, 2] < g.spacing)
    fluid = snap["cluster_id"] < 0
    dist = np.hypot(pos[:, 0] - g.pillar_x, g.dy(pos[:, 1])) - g.pillar_radius
    close = bottom & (dist < near * g.spacing)
    x_from = g.pillar_x - g.pillar_radius - near * g.spacing
    far = bottom & ~close & (pos[:, 0] >= x_from)

    def frac(m):
        n = int(m.sum())
        return (float((m & fluid).sum() / n) if n else float("nan")), n

    f_near, n_near = frac(close)
    f_far, n_far = frac(far)
    return {"near": f_near, "n_near": n_near, "elsewhere": f_far, "n_elsewhere": n_far}
