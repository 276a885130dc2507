"""Render the seed scene's views (configs/obstacle_slope.ini) with ParaView.

    pvpython scripts/paraview_views.py OUT/snapshot.xmf [--time T ...] [-o DIR] [--size W H]
    xvfb-run -a pvpython scripts/paraview_views.py ...      # where there is no display

Opens the run's XDMF series with ParaView's default reader (as a user does)
and writes, for each time asked for (default: the last time step), PNGs named
tNNNNNN_top.png, tNNNNNN_bed.png and tNNNNNN_side.png (t = 2000: t002000_*):

- top: seen from above, down the bed normal (z in the slope frame): each
  cluster its own colour, fluid ice dark blue and small, the pillar and the
  headwall grey, the bed a pale rectangle under them (paper Figs. 2-4);
- bed: the lowest ice layer (centres less than one spacing above the bed)
  seen from below, the solids hidden except the lowest layer of the pillar and
  the headwall (grey): cluster particles warm, fluid cool (Fig. 5); y runs the
  other way;
- side: the slope seen from the side (from -y) in the lab frame, rotated back
  by the slope angle, at true aspect (Fig. 1).

The conventions are those of scripts/render_views.py (the matplotlib views of
a single .h5 snapshot), with two differences: these are 3-D renderings of
spheres (the particles nearest the camera hide those behind them), and a
cluster's colour is keyed on its cluster_id, because the XDMF series does not
list the particle ids render_views.py keys it on. cluster_id numbers the
clusters afresh every step, so colours are per snapshot, not stable in time.

The slope angle, spacing and scene type come from the run's resolved config,
config.ini, which glacier_sph writes into its output folder (pvpython has no
h5py to read the snapshots' `config` attribute). --angle overrides the angle
(and is used, default 10, with a warning, where there is no config.ini).

Each image is framed tightly on what it shows; its width is --size's W
(default 1600) and its height follows the view's aspect, unless --size gives
both (the view is then fitted inside, centred). Prints each file it writes.
Exit 0 when done, 2 with a message for a bad argument, a missing file, a time
not in the series or a snapshot without kind or cluster_id (output.fields can
leave them out), 1 when ParaView cannot render (no display).
"""
import argparse
import os
import sys
import xml.etree.ElementTree as ET

# The project's reader of the resolved config (numpy only; pvpython has it).
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from glacier_tools.reader import parse_config_text  # noqa: E402

PROG = "paraview_views.py"
VIEWS = ("top", "bed", "side")
FLUID_BLUE = (0.05, 0.1, 0.45)
FLUID_COOL = (0.2, 0.45, 0.95)
SOLID_GREY = (0.55, 0.55, 0.55)
BED_PALE = (0.9, 0.9, 0.88)
GOLDEN = 0.6180339887498949


class Refused(Exception):
    """A problem with what the user asked for: reported as one line, exit 2."""


# --- the run's resolved config ----------------------------------------------------------------


def read_config(h5path):
    """{"section.key": value} of the run's resolved config: config.ini, which
    glacier_sph writes beside its output (pvpython has no h5py to read the
    snapshot's own `config` attribute); {} where there is none."""
    path = os.path.join(os.path.dirname(os.path.abspath(h5path)), "config.ini")
    try:
        with open(path, encoding="utf-8") as f:
            return parse_config_text(f.read())
    except OSError:
        return {}


# --- the XDMF series --------------------------------------------------------------------------


def series_files(xmf):
    """[(time, .h5 path, names of the arrays)] of the grids the XDMF series
    lists, in order."""
    try:
        root = ET.parse(xmf).getroot()
    except ET.ParseError as e:
        raise Refused(f"{xmf}: not an XDMF file ({e})") from None
    out = []
    folder = os.path.dirname(os.path.abspath(xmf))
    for grid in root.iter("Grid"):
        if grid.get("GridType") == "Collection":
            continue
        t = grid.find("Time")
        item = grid.find("Geometry/DataItem")
        if t is None or item is None or not item.text:
            continue
        h5 = os.path.join(folder, item.text.strip().split(":", 1)[0])
        arrays = [a.get("Name") for a in grid.findall("Attribute")]
        out.append((float(t.get("Value")), h5, arrays))
    return out


def series_for_snapshot(h5):
    """An .h5 snapshot given instead: the XDMF series beside it that lists it, and its time."""
    folder = os.path.dirname(os.path.abspath(h5))
    for name in sorted(os.listdir(folder)):
        if not name.endswith(".xmf"):
            continue
        xmf = os.path.join(folder, name)
        try:
            files = series_files(xmf)
        except Refused:
            continue
        for t, path, _ in files:
            if os.path.exists(path) and os.path.samefile(path, h5):
                return xmf, t
    raise Refused(f"{h5}: no XDMF series beside it lists this snapshot (ParaView reads the "
                  "snapshots through the run's snapshot.xmf; a snapshot_failure.h5 is in none)")


def time_tag(t):
    """t = 2000 -> t002000; a time that is not a whole number keeps its fraction."""
    if abs(t - round(t)) < 1e-9 * max(1.0, abs(t)):
        return f"t{int(round(t)):06d}"
    return f"t{t:013.6f}".rstrip("0")


# --- what each view shows ---------------------------------------------------------------------


def hsv_to_rgb(h, s, v):
    import numpy as np

    i = np.floor(h * 6.0).astype(int) % 6
    f = h * 6.0 - np.floor(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    r = np.choose(i, [v, q, p, p, t, v])
    g = np.choose(i, [t, v, v, q, p, p])
    b = np.choose(i, [p, p, t, v, v, q])
    return np.stack([r, g, b], axis=1)


def cluster_colours(cid):
    """Distinct colours, hue spread by the golden ratio (render_views.py's)."""
    import numpy as np

    hue = np.mod(cid.astype(float) * GOLDEN, 1.0)
    return hsv_to_rgb(hue, np.full_like(hue, 0.8), np.full_like(hue, 0.95))


def warm_colours(cid):
    """Red to yellow per cluster, for the bed view (render_views.py's)."""
    import numpy as np

    k = cid.astype(float)
    hue = 0.15 * np.mod(k * GOLDEN, 1.0)
    sat = 0.75 + 0.25 * np.mod(k * 0.37, 1.0)
    return hsv_to_rgb(hue, sat, np.ones_like(hue))


def view_particles(view, pos, kind, cid, spacing):
    """(mask, rgb in [0, 1], radius) of the particles `view` shows."""
    import numpy as np

    n = len(kind)
    s = spacing
    ice = kind == 0
    fluid, member = ice & (cid < 0), ice & (cid >= 0)
    solid = ~ice
    rgb = np.zeros((n, 3))
    radius = np.zeros(n)

    def put(m, colour, r):
        rgb[m] = colour
        radius[m] = r

    if view == "top":
        # The bed is drawn as a pale rectangle (bed_rectangle), as in render_views.py.
        above = solid & (pos[:, 2] > 0.5 * s)
        put(above, SOLID_GREY, 0.3 * s)  # the pillar and the headwall
        put(fluid, FLUID_BLUE, 0.25 * s)
        put(member, cluster_colours(cid[member]), 0.5 * s)
        shown = ice | above
    elif view == "bed":
        low = (pos[:, 2] < s)
        bottom = ice & low
        pillar = solid & (pos[:, 2] > 0) & low
        put(bottom & fluid, FLUID_COOL, 0.45 * s)
        m = bottom & member
        put(m, warm_colours(cid[m]), 0.45 * s)
        put(pillar, SOLID_GREY, 0.45 * s)
        shown = bottom | pillar
    else:  # side
        put(solid, SOLID_GREY, 0.35 * s)
        put(fluid, FLUID_BLUE, 0.3 * s)
        put(member, cluster_colours(cid[member]), 0.45 * s)
        shown = np.ones(n, dtype=bool)
    return shown, rgb, radius


def bed_rectangle(pos, kind, spacing):
    """(x0, x1, y0, y1, z) of the bed's top surface, from its solid particles
    (centres at most half a spacing above z = 0), or None."""
    bed = (kind != 0) & (pos[:, 2] <= 0.5 * spacing)
    if not bed.any():
        return None
    p = pos[bed]
    h = 0.5 * spacing
    return (p[:, 0].min() - h, p[:, 0].max() + h, p[:, 1].min() - h, p[:, 1].max() + h,
            p[:, 2].max() + h)


# --- rendering --------------------------------------------------------------------------------

# Camera per view: the direction it looks in and its up vector (slope frame;
# the side view's data are rotated to the lab frame first). The screen's right
# is direction x up: +x in all three.
CAMERAS = {
    "top": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "bed": ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),  # from below: y runs downwards
    "side": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),  # from -y, lab Z up
}


def polydata(points, rgb, radius):
    import numpy as np
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray

    n = len(points)
    pd = vtk.vtkPolyData()
    pts = vtk.vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(points, dtype=np.float64), deep=1))
    pd.SetPoints(pts)
    cells = vtk.vtkCellArray()
    cells.SetData(numpy_to_vtkIdTypeArray(np.arange(n + 1, dtype=vtk_id_dtype()), deep=1),
                  numpy_to_vtkIdTypeArray(np.arange(n, dtype=vtk_id_dtype()), deep=1))
    pd.SetVerts(cells)
    colours = numpy_to_vtk(np.ascontiguousarray(np.round(rgb * 255), dtype=np.uint8), deep=1)
    colours.SetName("rgb")
    pd.GetPointData().AddArray(colours)
    r = numpy_to_vtk(np.ascontiguousarray(radius, dtype=np.float64), deep=1)
    r.SetName("radius")
    pd.GetPointData().AddArray(r)
    return pd


def vtk_id_dtype():
    import numpy as np
    import vtk

    return np.int64 if vtk.vtkIdTypeArray().GetDataTypeSize() == 8 else np.int32


def frame(view, bounds, name, size):
    """Points the camera of `view` along the view's direction and fits `bounds`
    (of what is shown, radii included) tightly into the image; returns the
    image size (W, H)."""
    direction, up = CAMERAS[name]
    lo, hi = bounds[0::2], bounds[1::2]
    centre = [0.5 * (a + b) for a, b in zip(lo, hi)]
    right = (direction[1] * up[2] - direction[2] * up[1],
             direction[2] * up[0] - direction[0] * up[2],
             direction[0] * up[1] - direction[1] * up[0])
    w = sum(abs(c) * (b - a) for c, a, b in zip(right, lo, hi))
    h = sum(abs(c) * (b - a) for c, a, b in zip(up, lo, hi))
    w, h = max(w, 1e-6), max(h, 1e-6)
    width, height = size
    if height is None:
        height = max(16, int(round(width * h / w)))
    scale = max(0.5 * h, 0.5 * w * height / width)
    depth = sum(abs(c) * (b - a) for c, a, b in zip(direction, lo, hi)) + 10.0
    view.CameraFocalPoint = centre
    view.CameraPosition = [c - depth * d for c, d in zip(centre, direction)]
    view.CameraViewUp = list(up)
    view.CameraParallelProjection = 1
    view.CameraParallelScale = scale
    view.ViewSize = [width, height]
    return width, height


def make_view():
    from paraview.simple import CreateView

    view = CreateView("RenderView")
    view.OrientationAxesVisibility = 0
    if hasattr(view, "UseColorPaletteForBackground"):
        view.UseColorPaletteForBackground = 0
    view.Background = [1.0, 1.0, 1.0]
    # The light kit's warm key and cool fill lights would tint the colours.
    for light in ("KeyLightWarmth", "FillLightWarmth", "BackLightWarmth", "HeadLightWarmth"):
        setattr(view, light, 0.5)
    rw = view.GetRenderWindow()
    if rw.GetClassName() == "vtkXOpenGLRenderWindow" and not os.environ.get("DISPLAY"):
        print(f"{PROG}: error: this ParaView renders through X and there is no display: "
              "run it under xvfb-run -a (apt-get install xvfb)", file=sys.stderr)
        sys.exit(1)
    return view


def render_view(view, name, pd, angle, size, path, label, bed=None):
    from paraview.simple import (Delete, Hide, Plane, SaveScreenshot, Show, Text, Transform,
                                 TrivialProducer)

    src = TrivialProducer()
    src.GetClientSideObject().SetOutput(pd)
    shown = src
    if name == "side":
        shown = Transform(Input=src)
        shown.Transform = "Transform"
        shown.Transform.Rotate = [0.0, angle, 0.0]  # slope frame -> lab frame (about y)
        shown.TransformAllInputVectors = 0  # rgb is no vector to rotate
    shown.UpdatePipeline()
    b = list(shown.GetDataInformation().GetBounds())
    r = max(pd.GetPointData().GetArray("radius").GetRange()[1], 0.0)
    for i in range(3):
        b[2 * i] -= r
        b[2 * i + 1] += r
    d = Show(shown, view)
    d.SetRepresentationType("Point Gaussian")
    d.ShaderPreset = "Sphere"
    d.ScaleByArray = 1
    d.SetScaleArray = ["POINTS", "radius"]
    d.UseScaleFunction = 0  # the radius array is the radius
    d.GaussianRadius = 1.0
    d.ColorArrayName = ["POINTS", "rgb"]
    d.MapScalars = 0  # rgb holds the colours themselves
    extras = []
    if bed is not None:  # the top view's pale bed, unlit, under the particles
        x0, x1, y0, y1, z = bed
        plane = Plane(Origin=[x0, y0, z], Point1=[x1, y0, z], Point2=[x0, y1, z])
        pdisp = Show(plane, view)
        pdisp.ColorArrayName = ["POINTS", ""]
        pdisp.AmbientColor = pdisp.DiffuseColor = list(BED_PALE)
        pdisp.Ambient, pdisp.Diffuse, pdisp.Specular = 1.0, 0.0, 0.0
        extras.append(plane)
        b = [min(b[0], x0), max(b[1], x1), min(b[2], y0), max(b[3], y1), min(b[4], z), b[5]]
    width, height = frame(view, b, name, size)
    text = None
    if label:
        text = Text(Text=label)
        td = Show(text, view)
        td.FontSize = 14
        td.Color = [0.0, 0.0, 0.0]
        td.WindowLocation = "Upper Left Corner"
    SaveScreenshot(path, view, ImageResolution=[width, height], TransparentBackground=0)
    if text is not None:
        extras.append(text)
    for e in extras:
        Hide(e, view)
        Delete(e)
    Hide(shown, view)
    if shown is not src:
        Delete(shown)
    Delete(src)


def pick_times(requested, times):
    if not times:
        raise Refused("the series has no time steps")
    if not requested:
        return [times[-1]]
    out = []
    for item in requested:
        for word in item.split(","):
            word = word.strip()
            if not word:
                continue
            if word == "all":
                out.extend(times)
                continue
            if word == "last":
                out.append(times[-1])
                continue
            try:
                t = float(word)
            except ValueError:
                raise Refused(f"--time {word!r}: not a number, 'last' or 'all'") from None
            hit = [s for s in times if abs(s - t) <= 1e-6 * max(1.0, abs(t))]
            if not hit:
                listed = ", ".join(f"{s:g}" for s in times[:12])
                more = ", ..." if len(times) > 12 else ""
                raise Refused(f"t = {t:g} is not in the series (its {len(times)} time steps: "
                              f"{listed}{more})")
            out.append(hit[0])
    return list(dict.fromkeys(out))


def main():
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("series", help="the run's snapshot.xmf (or one of its .h5 snapshots)")
    ap.add_argument("--time", action="append", metavar="T",
                    help="time step(s) to render, repeatable or comma-separated; 'all'; "
                         "default: the last")
    ap.add_argument("-o", "--outdir", help="folder for the PNGs (default: beside the series)")
    ap.add_argument("--size", nargs="+", type=int, metavar="PX",
                    help="W or W H: image width, or width and height in pixels (default: "
                         "1600 wide, the height from each view's aspect)")
    ap.add_argument("--views", default=",".join(VIEWS), help="comma-separated: top, bed, side")
    ap.add_argument("--angle", type=float,
                    help="slope angle in degrees for the side view (default: from the "
                         "snapshot's config; 10 where it has none)")
    ap.add_argument("--label", action="store_true",
                    help="write the view and its time in the image's upper left corner")
    args = ap.parse_args()

    try:
        views = [v.strip() for v in args.views.split(",") if v.strip()]
        bad = [v for v in views if v not in VIEWS]
        if bad or not views:
            raise Refused(f"--views: unknown view(s) {bad}; choose from {', '.join(VIEWS)}")
        size = (1600, None)
        if args.size:
            if len(args.size) > 2 or min(args.size) < 16 or max(args.size) > 16384:
                raise Refused("--size: W [H], each 16 to 16384 pixels")
            size = (args.size[0], args.size[1] if len(args.size) == 2 else None)
        path = args.series
        if not os.path.isfile(path):
            raise Refused(f"{path}: no such file")
        only = None
        if path.endswith(".h5"):
            path, only = series_for_snapshot(path)
        files = series_files(path)
        if not files:
            raise Refused(f"{path}: the XDMF file lists no snapshots")
        outdir = args.outdir or os.path.dirname(os.path.abspath(path))
        requested = args.time or ([repr(only)] if only is not None else None)

        from paraview.simple import OpenDataFile

        reader = OpenDataFile(path)
        if reader is None:
            raise Refused(f"{path}: ParaView found no reader for it")
        tv = reader.TimestepValues
        if isinstance(tv, (int, float)):
            times = [float(tv)]
        else:
            times = [float(v) for v in tv] if tv else [files[0][0]]
        chosen = pick_times(requested, times)
        # Every step asked for, checked before any is rendered: its snapshot, what it holds
        # (the XDMF lists each step's arrays), its scene.
        steps = []
        for t in chosen:
            _, h5, names = min(files, key=lambda f: abs(f[0] - t))
            missing = [a for a in ("kind", "cluster_id") if a not in names]
            if missing:
                raise Refused(f"t = {t:g} ({os.path.basename(h5)}) has no "
                              f"{' or '.join(missing)}: output.fields left "
                              f"{'them' if len(missing) > 1 else 'it'} out; the views need "
                              "both (output.fields = all, the default, or a list with kind, "
                              "cluster_id)")
            config = read_config(h5)
            if config.get("scene.type", "obstacle_slope") != "obstacle_slope":
                raise Refused(f"{h5}: scene.type is {config['scene.type']!r}, "
                              "not obstacle_slope")
            steps.append((t, h5, config))
    except Refused as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2

    import numpy as np
    from vtk.numpy_interface import dataset_adapter as dsa

    view = make_view()
    os.makedirs(outdir, exist_ok=True)
    for t, h5, config in steps:
        reader.UpdatePipeline(t)
        data = reader.GetClientSideObject().GetOutputDataObject(0)
        arrays = dsa.WrapDataObject(data).PointData
        if "kind" not in arrays.keys() or "cluster_id" not in arrays.keys():
            print(f"{PROG}: error: t = {t:g}: ParaView shows no kind or cluster_id",
                  file=sys.stderr)
            return 2
        angle = args.angle
        if angle is None:
            if "slope.angle" in config:
                angle = float(config["slope.angle"])
            else:
                angle = 10.0
                print(f"{PROG}: warning: no [slope] angle in a config.ini beside {h5}; the side view uses "
                      "10 degrees (--angle sets it)", file=sys.stderr)
        spacing = float(config.get("scene.spacing", 1.0))
        pos = np.asarray(dsa.WrapDataObject(data).Points, dtype=np.float64).reshape(-1, 3)
        kind = np.asarray(arrays["kind"]).astype(np.int64).ravel()
        cid = np.asarray(arrays["cluster_id"]).astype(np.int64).ravel()
        n_clusters = len(np.unique(cid[(kind == 0) & (cid >= 0)]))
        for name in views:
            shown, rgb, radius = view_particles(name, pos, kind, cid, spacing)
            if not shown.any():
                print(f"{PROG}: warning: t = {t:g}: no ice on the bed; the {name} view shows "
                      "nothing", file=sys.stderr)
                shown = kind != 0  # an empty frame on the scene
                radius[shown] = 0.0
            pd = polydata(pos[shown], rgb[shown], radius[shown])
            out = os.path.join(outdir, f"{time_tag(t)}_{name}.png")
            label = None
            if args.label:
                what = {"top": f"top view: {n_clusters} clusters, fluid dark blue",
                        "bed": "bed view from below: clusters warm, fluid cool",
                        "side": f"side view, lab frame (slope {angle:g} deg)"}[name]
                label = f"{what}, t = {t:g}"
            bed = bed_rectangle(pos, kind, spacing) if name == "top" else None
            render_view(view, name, pd, angle, size, out, label, bed)
            print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
