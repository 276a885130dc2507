"""Reading glacier_sph snapshots (HDF5) and diagnostics (CSV).

Snapshot layout (see include/glacier/app/output.hpp): datasets position (N x 3),
connectivity, and those of output.fields (all by default): velocity (N x 3),
density, mass, kind (0 fluid, 1 boundary), cluster_id (-1 for fluid),
cluster_size, id; attributes time, step, particle_count, config, version,
git_revision, gravity (3 components; absent in snapshots written before it was
added). A restart point keeps the particle datasets output.fields left out in
its group `restart`, and the reader takes them from there; a snapshot that is
no restart point holds only what output.fields chose (`Snapshot.root_fields`).
"""
from __future__ import annotations

import csv
import glob
import os
from dataclasses import dataclass, field

import numpy as np

FIELDS = ("position", "velocity", "density", "mass", "kind", "cluster_id", "cluster_size", "id")


@dataclass
class Snapshot:
    path: str
    time: float
    step: int
    config: str
    version: str
    git_revision: str
    fields: dict = field(default_factory=dict)
    gravity: object = None  # numpy array of 3, or None where the snapshot has none

    root_fields: tuple = FIELDS  # the particle datasets at the file's root (output.fields)

    def __len__(self):
        return len(self.fields["position"])

    def __getitem__(self, name):
        if name not in self.fields:
            raise KeyError(f"{self.path}: holds no '{name}' (output.fields left it out, and the "
                           f"snapshot is no restart point; it holds {sorted(self.fields)})")
        return self.fields[name]

    @property
    def fluid(self):
        """Mask of fluid (ice) particles."""
        return self["kind"] == 0

    def settings(self) -> dict:
        """The run's resolved configuration as {"section.key": "value"}."""
        return parse_config_text(self.config)

    def setting(self, key: str, kind=str):
        """One resolved config value, converted by `kind` (str, float, int, bool)."""
        value = self.settings()[key]
        if kind is bool:
            return value.lower() in ("true", "on", "yes", "1")
        return kind(value)


def parse_config_text(text: str) -> dict:
    """Parses the resolved configuration stored in a snapshot (INI, `# origin`
    comments) into {"section.key": "value"}."""
    out, section = {}, ""
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1].strip()
            continue
        key, _, value = line.partition("=")
        out[f"{section}.{key.strip()}"] = value.strip().strip('"')
    return out


def _text(value):
    return value.decode() if isinstance(value, bytes) else str(value)


def read_snapshot(path: str) -> Snapshot:
    """Reads one snapshot; raises ValueError naming the file when it is not one."""
    import h5py  # only the snapshot reader needs it

    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise ValueError(f"{path}: not a readable HDF5 snapshot ({e})") from e
    with f:
        if "position" not in f:
            raise ValueError(f"{path}: missing dataset 'position'")
        root = tuple(name for name in FIELDS if name in f)
        data = {name: f[name][()] for name in root}
        group = f["restart"] if "restart" in f else None
        for name in FIELDS:
            if name not in data and group is not None:
                if name not in group:
                    raise ValueError(f"{path}: dataset '{name}' is missing (at the root and in "
                                     "the restart group)")
                data[name] = group[name][()]
        a = f.attrs
        snap = Snapshot(path=path, time=float(a["time"]), step=int(a["step"]),
                        config=_text(a["config"]), version=_text(a["version"]),
                        git_revision=_text(a["git_revision"]), fields=data,
                        gravity=a["gravity"][()] if "gravity" in a else None,
                        root_fields=root)
        n = int(a["particle_count"])
    if any(len(v) != n for v in data.values()):
        raise ValueError(f"{path}: datasets disagree with particle_count = {n}")
    return snap


def snapshot_files(folder: str, prefix: str = "snapshot") -> list[str]:
    """The snapshots of one series in a folder, in order."""
    return sorted(glob.glob(os.path.join(folder, f"{prefix}_[0-9]*.h5")))


def read_diagnostics(path: str) -> dict:
    """diagnostics.csv as a dict of numpy arrays (dt_limit stays text)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: no diagnostics rows")
    out = {}
    for key in rows[0]:
        values = [r[key] for r in rows]
        out[key] = np.array(values) if key == "dt_limit" else np.array(values, dtype=float)
    return out
