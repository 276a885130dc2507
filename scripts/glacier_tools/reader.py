"""Reading glacier_sph snapshots (HDF5) and diagnostics (CSV).

Snapshot layout (see include/glacier/app/output.hpp): datasets position (N x 3),
velocity (N x 3), density, mass, kind (0 fluid, 1 boundary), cluster_id
(-1 for fluid), cluster_size, id, connectivity; attributes time, step,
particle_count, config, version, git_revision, gravity (3 components; absent
in snapshots written before it was added).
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

    def __len__(self):
        return len(self.fields["id"])

    def __getitem__(self, name):
        return self.fields[name]

    @property
    def fluid(self):
        """Mask of fluid (ice) particles."""
        return self.fields["kind"] == 0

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
        missing = [name for name in FIELDS if name not in f]
        if missing:
            raise ValueError(f"{path}: missing datasets {missing}")
        data = {name: f[name][()] for name in FIELDS}
        a = f.attrs
        snap = Snapshot(path=path, time=float(a["time"]), step=int(a["step"]),
                        config=_text(a["config"]), version=_text(a["version"]),
                        git_revision=_text(a["git_revision"]), fields=data,
                        gravity=a["gravity"][()] if "gravity" in a else None)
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
