#!/usr/bin/env python3
"""Animate an obstacle-slope run: one view of every snapshot, as a GIF or MP4.

    python scripts/make_movie.py out/obstacle_slope [--view top] [-o movie.gif]
        [--every N] [--fps F]

Renders the chosen view (top, side or bed; see render_views.py) of each
snapshot into a frames folder, then joins the frames: an MP4 through ffmpeg
when the output ends in .mp4 and ffmpeg is on the PATH, otherwise an animated
GIF through Pillow (installed with matplotlib). Colours of clusters are stable
from frame to frame (keyed on each cluster's smallest particle id). --every N
takes every N-th snapshot (the first and the last always). A view framed
tightly round what it shows may come out a few pixels larger or smaller from
one snapshot to the next; each frame is pasted onto the first one's size.
"""
import argparse
import glob
import os
import shutil
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from glacier_tools import snapshot_files  # noqa: E402
from render_views import VIEWS, render  # noqa: E402


def same_size(paths):
    """Pastes each frame onto a white canvas of the first frame's size."""
    from PIL import Image

    size = Image.open(paths[0]).size
    for p in paths[1:]:
        im = Image.open(p)
        if im.size == size:
            continue
        canvas = Image.new("RGB", size, "white")
        canvas.paste(im.convert("RGB").crop((0, 0) + size), (0, 0))
        canvas.save(p)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="output folder of an obstacle-slope run")
    ap.add_argument("--prefix", default="snapshot", help="snapshot prefix (output.prefix)")
    ap.add_argument("--view", default="top", choices=sorted(VIEWS))
    ap.add_argument("-o", "--output", help="movie file, .gif or .mp4 (default: FOLDER/VIEW.gif)")
    ap.add_argument("--fps", type=float, default=4)
    ap.add_argument("--every", type=int, default=1, help="every N-th snapshot (default: all)")
    args = ap.parse_args()
    if args.every < 1:
        print(f"make_movie.py: error: --every {args.every}: give 1 or more", file=sys.stderr)
        return 2
    snaps = snapshot_files(args.folder, args.prefix)
    if snaps:
        snaps = snaps[::args.every] + ([snaps[-1]] if (len(snaps) - 1) % args.every else [])
    if not snaps:
        print(f"make_movie.py: error: {args.folder}: no snapshots", file=sys.stderr)
        return 2
    out = args.output or os.path.join(args.folder, f"{args.view}.gif")
    frames = os.path.join(os.path.dirname(os.path.abspath(out)), f"frames_{args.view}")
    os.makedirs(frames, exist_ok=True)
    for old in glob.glob(os.path.join(frames, "*.png")):
        os.remove(old)
    paths = []
    try:
        for s in snaps:
            paths += render(s, frames, [args.view])
    except ValueError as e:
        print(f"make_movie.py: error: {e}", file=sys.stderr)
        return 2
    same_size(paths)
    if out.endswith(".mp4"):
        if shutil.which("ffmpeg") is None:
            print("make_movie.py: error: ffmpeg is not installed; write a .gif instead",
                  file=sys.stderr)
            return 2
        # Frames are numbered in snapshot order; ffmpeg reads them as a sequence.
        for k, p in enumerate(paths):
            os.replace(p, os.path.join(frames, f"frame_{k:06d}.png"))
        subprocess.run(["ffmpeg", "-y", "-loglevel", "error", "-framerate", str(args.fps), "-i",
                        os.path.join(frames, "frame_%06d.png"), "-vf",
                        "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", out], check=True)
    else:
        from PIL import Image

        images = [Image.open(p).convert("P", palette=Image.ADAPTIVE) for p in paths]
        images[0].save(out, save_all=True, append_images=images[1:],
                       duration=int(1000 / args.fps), loop=0)
    print(f"wrote {out} ({len(paths)} frames from {frames})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
