"""Opens a glacier_sph XDMF series in ParaView with its default reader and
checks that every time step shows every particle with all its arrays, with the
field ranges the HDF5 snapshots hold; renders the last step to a PNG.

    pvpython tests/scripts/check_xdmf_paraview.py OUT/snapshot.xmf N_PARTICLES N_STEPS \
        [RANGES [PNG]]

RANGES: a file with one line per time step, "density_min density_max
speed_max [ARRAYS]" (from the HDF5, by h5py; nan where the step has no density;
ARRAYS, comma-separated, the arrays the step holds where output.fields chose
fewer than all). PNG: where to render the last step
(off-screen; under xvfb-run where there is no display). Exit 0 when it holds,
1 (with a message) when it does not.
"""
import math
import sys
from math import nan

from paraview.simple import OpenDataFile  # noqa: E402

ARRAYS = ("velocity", "density", "kind", "cluster_id", "cluster_size")


def main():
    path, n, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    expected = []
    if len(sys.argv) > 4:
        with open(sys.argv[4]) as f:
            expected = [line.split() for line in f if line.strip()]
        if len(expected) != steps:
            sys.exit(f"{sys.argv[4]}: {len(expected)} lines for {steps} time steps")
    reader = OpenDataFile(path)
    if reader is None:
        sys.exit(f"ParaView found no reader for {path}")
    name = reader.GetXMLName()
    times = list(reader.TimestepValues) if reader.TimestepValues else [0.0]
    print(f"reader {name}, {len(times)} time steps")
    if len(times) != steps:
        sys.exit(f"expected {steps} time steps, ParaView shows {len(times)}")
    speeds = []
    for k, t in enumerate(times):
        want = ARRAYS
        if expected and len(expected[k]) > 3:
            want = tuple(expected[k][3].split(","))
        reader.UpdatePipeline(t)
        info = reader.GetDataInformation()
        points = info.GetNumberOfPoints()
        cells = info.GetNumberOfCells()
        arrays = [reader.PointData.GetArray(i).GetName()
                  for i in range(reader.PointData.GetNumberOfArrays())]
        print(f"t = {t:g}: {points} points, {cells} cells, arrays {arrays}")
        if points != n or cells != n:
            sys.exit(f"t = {t:g}: expected {n} points and cells")
        missing = [a for a in want if a not in arrays]
        extra = [a for a in arrays if a not in want and a in ARRAYS]
        if missing or extra:
            sys.exit(f"t = {t:g}: arrays missing: {missing}, not in the snapshot: {extra}")
        if "kind" in want:
            rng = reader.PointData["kind"].GetRange()
            if rng[0] < 0 or rng[1] > 1:
                sys.exit(f"kind out of range: {rng}")
        speeds.append(max(abs(c) for c in reader.PointData["velocity"].GetRange(-1)))
        if expected:
            density = reader.PointData["density"].GetRange() if "density" in want else (nan, nan)
            got = (*density, speeds[-1])
            hdf5 = [float(v) for v in expected[k][:3]]
            for name, a, b in zip(("density min", "density max", "speed max"), got, hdf5):
                if math.isnan(b) and math.isnan(a):
                    continue
                if abs(a - b) > 1e-9 * max(1.0, abs(b)):
                    sys.exit(f"t = {t:g}: {name} {a!r} in ParaView, {b!r} in the HDF5")
    # The series is a real time series: the flow starts at rest and moves later.
    if len(times) > 1 and not speeds[-1] > speeds[0]:
        sys.exit(f"the last time step is not moving faster than the first: {speeds}")
    if len(sys.argv) > 5:
        from paraview.simple import ColorBy, GetActiveViewOrCreate, ResetCamera, SaveScreenshot, Show

        view = GetActiveViewOrCreate("RenderView")
        view.ViewSize = [640, 480]
        view.ViewTime = times[-1]
        display = Show(reader, view)
        ColorBy(display, ("POINTS", "velocity", "Magnitude"))
        ResetCamera(view)
        SaveScreenshot(sys.argv[5], view)
        print(f"rendered t = {times[-1]:g} to {sys.argv[5]}")
    print("ok")


if __name__ == "__main__":
    main()
