"""Draw the figures of docs/guide/how-it-works.md from the engine itself.

Run from the repository root: ``python docs/img/how_it_works.py``. Writes

- ``sweep.png``: the Meuse survey (sample_data/meuse.csv) in scan-line order, the TIN of its
  first points (after each insertion the sweep's TIN is the Delaunay TIN of the points so far),
  the convex hull, the previous point p(i-1), the next point p(i), the hull edges it sees
  (found by walking out from p(i-1)'s two hull edges) and the triangles it adds;
- ``flip.png``: the flip test on four points: D inside the circle through A, B, C makes the edge
  AB illegal (S < 0, angle C + angle D > 180 degrees); the flip replaces it by CD;
- ``strips.png``: how a large point set is cut into vertical strips, each swept along y, then
  joined (uniform random points; the strip edges the engine would use at 20,000 points and up).
"""

import csv
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

import tinbuild  # noqa: E402
from tinbuild.kernels.predicates import orient2d  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
MEUSE = os.path.join(HERE, "..", "..", "sample_data", "meuse.csv")


def meuse_points() -> np.ndarray:
    with open(MEUSE, newline="") as fh:
        rows = list(csv.DictReader(fh))
    xyz = np.array([[float(r["x"]), float(r["y"]), float(r["elev"])] for r in rows])
    order = np.lexsort((xyz[:, 1], xyz[:, 0]))  # scan-line order: x, then y
    return xyz[order]


def hull_loop(tin) -> list[int]:
    """The hull's vertices, CCW (hull_table rows: edge, start, end)."""
    return [int(v) for v in tin.hull_table[:, 1]]


def sweep_figure(path: str, k: int = 102) -> None:
    pts = meuse_points()
    tin = tinbuild.triangulate(pts[:k], threads=1, join_runs=False)
    P = tin.points
    new = pts[k]
    fig, ax = plt.subplots(figsize=(6.4, 6.4), layout="constrained")
    ax.triplot(P[:, 0], P[:, 1], tin.triangles, color="0.55", lw=0.6)
    ax.plot(pts[k:, 0], pts[k:, 1], ".", color="0.75", ms=4, label="points not swept yet")
    loop = hull_loop(tin)
    hull = P[loop + loop[:1]]
    ax.plot(hull[:, 0], hull[:, 1], color="tab:blue", lw=1.6, label="convex hull")
    visible = []
    for a, b in zip(loop, loop[1:] + loop[:1], strict=True):
        if orient2d(P[a, 0], P[a, 1], P[b, 0], P[b, 1], new[0], new[1]) < 0:  # new right of ab
            visible.append((a, b))
    for a, b in visible:
        ax.plot(P[[a, b], 0], P[[a, b], 1], color="tab:red", lw=2.4)
        ax.add_patch(Polygon([P[a, :2], P[b, :2], new[:2]], closed=True, fill=True,
                             fc=(1, 0.6, 0.6, 0.35), ec="tab:red", ls="--", lw=1))  # fmt: skip
    prev = pts[k - 1]
    ax.plot(*prev[:2], "o", color="tab:orange", ms=8, label="p(i-1), on the hull (theorem 1)")
    ax.plot(*new[:2], "o", color="tab:red", ms=8, label="p(i), the next point")
    ax.plot([], [], color="tab:red", lw=2.4, label=f"hull edges p(i) sees ({len(visible)})")
    ax.axvline(new[0], color="tab:red", lw=0.6, ls=":")
    ax.set_aspect("equal")
    ax.set_title(f"The sweep after {k} of {len(pts)} points (Meuse survey)", fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])
    fig.savefig(path, dpi=110)
    plt.close(fig)


def circumcircle(a, b, c):
    d = 2 * (a[0] * (b[1] - c[1]) + b[0] * (c[1] - a[1]) + c[0] * (a[1] - b[1]))
    ux = ((a @ a) * (b[1] - c[1]) + (b @ b) * (c[1] - a[1]) + (c @ c) * (a[1] - b[1])) / d
    uy = ((a @ a) * (c[0] - b[0]) + (b @ b) * (a[0] - c[0]) + (c @ c) * (b[0] - a[0])) / d
    centre = np.array([ux, uy])
    return centre, float(np.hypot(*(a - centre)))


def flip_figure(path: str) -> None:
    A, B = np.array([0.0, 0.0]), np.array([4.0, 0.6])
    C, D = np.array([1.6, 2.4]), np.array([2.4, -0.9])
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.6), layout="constrained")
    for ax, (edge, tris, title) in zip(axes, [
        ((A, B), [(A, B, C), (B, A, D)], "AB is illegal: D lies inside the circle ABC (S < 0)"),
        ((C, D), [(C, A, D), (D, B, C)], "after the flip: CD, both circles empty"),
    ], strict=True):  # fmt: skip
        for tri in tris:
            ax.add_patch(Polygon(tri, closed=True, fc=(0.85, 0.9, 1.0), ec="0.3", lw=1))
            centre, r = circumcircle(*tri)
            ax.add_patch(Circle(centre, r, fill=False, ls="--", ec="0.5", lw=0.8))
        ax.plot(*np.array(edge).T, color="tab:red", lw=2.5)
        for name, p in zip("ABCD", (A, B, C, D), strict=True):
            ax.plot(*p, "ko", ms=4)
            ax.annotate(name, p, textcoords="offset points", xytext=(5, 5), fontsize=11)
        ax.set_title(title, fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlim(-2.2, 6.2)
        ax.set_ylim(-3.2, 4.2)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.savefig(path, dpi=110)
    plt.close(fig)


def strips_figure(path: str, n: int = 900, strips: int = 5) -> None:
    rng = np.random.default_rng(7)
    pts = rng.uniform(0, 1, (n, 2))
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]
    cuts = np.linspace(0, n, strips + 1).astype(int)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    colours = plt.get_cmap("tab10")
    for s in range(strips):
        part = pts[cuts[s] : cuts[s + 1]]
        tin = tinbuild.triangulate(np.column_stack([part, np.zeros(len(part))]), threads=1)
        ax.triplot(tin.points[:, 0], tin.points[:, 1], tin.triangles, color=colours(s), lw=0.4)
        if s:
            ax.axvline(part[0, 0], color="k", lw=0.8, ls=":")
    ax.set_title("Vertical strips, each swept along y, then joined left to right by the zipper",
                 fontsize=9)  # fmt: skip
    ax.set_xticks([])
    ax.set_yticks([])
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main() -> None:
    sweep_figure(os.path.join(HERE, "sweep.png"))
    flip_figure(os.path.join(HERE, "flip.png"))
    strips_figure(os.path.join(HERE, "strips.png"))


if __name__ == "__main__":
    main()
