#!/usr/bin/env python3
"""Plot simulated against analytic film profiles.

Each input is a CSV written by `glacier_sph configs/film.ini --profile-csv FILE`
(columns z, u, u_exact). Writes one PNG with every profile and the analytic
curve u(z) = (g sin a / nu)(delta z - z^2/2), and prints the relative L2 error
of each file.

    python scripts/plot_film.py docs/data/film_*.csv -o docs/img/film_profile.png
"""
import argparse
import csv
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_profile(path):
    z, u, ue = [], [], []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            z.append(float(row["z"]))
            u.append(float(row["u"]))
            ue.append(float(row["u_exact"]))
    if not z:
        sys.exit(f"plot_film: {path} holds no profile rows")
    return z, u, ue


def rel_l2(u, ue):
    num = sum((a - b) ** 2 for a, b in zip(u, ue))
    den = sum(b * b for b in ue)
    return math.sqrt(num / den)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("profiles", nargs="+", help="profile CSV files")
    ap.add_argument("-o", "--output", default="film_profile.png", help="PNG to write")
    args = ap.parse_args()

    fig, ax = plt.subplots(figsize=(5, 4.5), dpi=120)
    zmax = 0.0
    for path in args.profiles:
        z, u, ue = read_profile(path)
        err = rel_l2(u, ue)
        zmax = max(zmax, max(z))
        label = f"{path.rsplit('/', 1)[-1].removesuffix('.csv')}: {len(z)} layers, L2 {100 * err:.2f}%"
        ax.plot(u, z, "o", ms=4, label=label)
        print(f"{path}: {len(z)} layers, relative L2 error {err:.4%}")
    # The analytic curve through the last file's points (all share delta and u_s).
    z, u, ue = read_profile(args.profiles[-1])
    # u_exact = c (delta z - z^2/2) with delta = 1 in the built-in scene; recover c.
    c = ue[-1] / (z[-1] - 0.5 * z[-1] ** 2)
    zz = [i / 200 for i in range(201)]
    ax.plot([c * (q - 0.5 * q * q) for q in zz], zz, "k-", lw=1, label="analytic")
    ax.set_xlabel("u (x velocity)")
    ax.set_ylabel("z (height above the bed)")
    ax.set_title("Newtonian film on a 10° incline")
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.output)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
