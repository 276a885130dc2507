"""Opens a glacier_sph run's output with h5py through the project's reader and
checks it against what the run was asked to do.

    python tests/scripts/check_snapshot_h5py.py OUT N_PARTICLES N_SNAPSHOTS END_TIME DT

A run ends at the first step at or past END_TIME, so the last time is within DT of it.
"""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scripts"))

import numpy as np  # noqa: E402

from glacier_tools import read_diagnostics, read_snapshot, snapshot_files  # noqa: E402


def fail(msg):
    sys.exit(f"check_snapshot_h5py: {msg}")


def main():
    folder, n, count = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    end, dt = float(sys.argv[4]), float(sys.argv[5])
    files = snapshot_files(folder)
    if len(files) != count:
        fail(f"expected {count} snapshots, found {files}")
    snaps = [read_snapshot(f) for f in files]
    for s in snaps:
        if len(s) != n:
            fail(f"{s.path}: {len(s)} particles, expected {n}")
        if s["position"].shape != (n, 3) or s["velocity"].shape != (n, 3):
            fail(f"{s.path}: position/velocity shape {s['position'].shape}")
        if sorted(s["id"]) != list(range(n)):
            fail(f"{s.path}: ids are not a permutation of 0..N-1")
        if "[correction]" not in s.config or not s.version:
            fail(f"{s.path}: config or version attribute missing")
        if not np.all(np.isfinite(s["position"])):
            fail(f"{s.path}: non-finite positions")
    if snaps[0].time != 0 or not end <= snaps[-1].time < end + dt:
        fail(f"times {snaps[0].time} .. {snaps[-1].time}, expected 0 .. {end}")
    if not np.all(snaps[0]["velocity"] == 0):
        fail("the first snapshot is not at rest")
    if not np.abs(snaps[-1]["velocity"][snaps[-1].fluid]).max() > 0:
        fail("the last snapshot does not move")
    # Boundary particles never move: same position for the same id.
    a, b = snaps[0], snaps[-1]
    wall_a = {i: p for i, p, k in zip(a["id"], a["position"], a["kind"]) if k == 1}
    for i, p, k in zip(b["id"], b["position"], b["kind"]):
        if k == 1 and not np.array_equal(p, wall_a[i]):
            fail(f"boundary particle {i} moved")
    d = read_diagnostics(os.path.join(folder, "diagnostics.csv"))
    if d["step"][0] != 1 or d["time"][-1] != snaps[-1].time:
        fail("diagnostics do not cover the run")
    print(f"ok: {len(files)} snapshots of {n} particles, {len(d['step'])} diagnostics rows")


if __name__ == "__main__":
    main()
