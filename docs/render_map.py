#!/usr/bin/env python3
"""Render an rmap cell dump (`rmap insert ... --dump cells.csv`) as a PNG, headless.

Two views of the occupied cells, coloured by height: from above (each column shows its
highest occupied cell) and an oblique 3D view. Used for the map picture in docs/GUIDE.md:

    rmap insert ../shared/data/lidar/kitti_velodyne_000000.bin --res 0.2 --dump kitti.csv
    python3 docs/render_map.py kitti.csv docs/img/kitti_map.png --title "KITTI frame 000000, 0.2 m"

Needs numpy and matplotlib (`pip install numpy matplotlib`); nothing else in rmap uses Python.
"""

import argparse
import csv

import matplotlib

matplotlib.use("Agg")  # headless
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read_occupied(path):
    xs, ys, zs, size = [], [], [], None
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row.get("state", "occupied") != "occupied":
                continue
            xs.append(float(row["x"]))
            ys.append(float(row["y"]))
            zs.append(float(row["z"]))
            size = float(row["size_x"])
    if not xs:
        raise SystemExit(f"{path}: no occupied cells")
    return np.array(xs), np.array(ys), np.array(zs), size


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dump", help="CSV from rmap insert --dump")
    ap.add_argument("png", help="the picture to write")
    ap.add_argument("--title", default="")
    ap.add_argument("--zmin", type=float, default=None, help="clip heights below (m)")
    ap.add_argument("--zmax", type=float, default=None, help="clip heights above (m)")
    a = ap.parse_args()

    x, y, z, size = read_occupied(a.dump)
    zlo = np.percentile(z, 1) if a.zmin is None else a.zmin
    zhi = np.percentile(z, 99) if a.zmax is None else a.zmax

    fig = plt.figure(figsize=(14, 6), dpi=110, layout="constrained")
    # From above: the highest cell of every column, drawn in order of height.
    top = fig.add_subplot(1, 2, 1)
    order = np.argsort(z)
    top.scatter(x[order], y[order], c=z[order], s=0.4, cmap="viridis", vmin=zlo, vmax=zhi,
                marker="s", linewidths=0)
    top.set_aspect("equal")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.set_title(f"from above: {len(x):,} occupied cells of {size:g} m")

    side = fig.add_subplot(1, 2, 2, projection="3d")
    near = (np.abs(x) < 30) & (np.abs(y) < 20)  # the neighbourhood of the sensor
    sc = side.scatter(x[near], y[near], z[near], c=z[near], s=0.6, cmap="viridis",
                      vmin=zlo, vmax=zhi, marker="s", linewidths=0, depthshade=False)
    side.set_xlabel("x (m)")
    side.set_ylabel("y (m)")
    side.set_zlabel("z (m)")
    side.set_box_aspect((60, 40, 14))
    side.set_zticks(np.arange(np.floor(zlo), np.ceil(zhi) + 1, 2.0))
    side.view_init(elev=28, azim=-120)
    side.set_title("within 30 m × 20 m of the sensor")
    fig.colorbar(sc, ax=[top, side], shrink=0.8, label="height z (m)")
    if a.title:
        fig.suptitle(a.title)
    fig.savefig(a.png)


if __name__ == "__main__":
    main()
