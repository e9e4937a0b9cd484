"""How tests/data/simple_DERIVED.copc.laz was made: the 1065 points of tests/data/simple.las
(same coordinates, classes, returns, intensities) as a COPC file, a 3-level octree of 34
nodes (every 8th point in the root, two in eight at level 1, the rest at level 2, each in the
voxel that holds it). laspy reads COPC but cannot write it; copclib (PyPI, not a tinbuild
dependency) can, in an environment of its own:

    python -m venv /tmp/copc && /tmp/copc/bin/pip install copclib laspy numpy
    /tmp/copc/bin/python tests/data/make_simple_copc.py tests/data/simple.las out.copc.laz
"""

import sys

import numpy as np


def main(src: str, out: str) -> None:
    import copclib as copc
    import laspy

    las = laspy.read(src)
    scale, offset = las.header.scales, las.header.offsets
    x, y, z = (np.asarray(v, dtype=np.float64) for v in (las.x, las.y, las.z))
    fields = {
        k: np.asarray(getattr(las, k)).astype(int)
        for k in ("classification", "return_number", "number_of_returns", "intensity")
    }
    lo = np.array([x.min(), y.min(), z.min()])
    hi = np.array([x.max(), y.max(), z.max()])
    center, half = (lo + hi) / 2, float((hi - lo).max() / 2) + 1.0
    cfg = copc.CopcConfigWriter(6, copc.Vector3(*scale), copc.Vector3(*offset))
    cfg.copc_info.center_x, cfg.copc_info.center_y, cfg.copc_info.center_z = map(float, center)
    cfg.copc_info.halfsize, cfg.copc_info.spacing = half, 2 * half / 32
    cfg.las_header.min, cfg.las_header.max = copc.Vector3(*lo), copc.Vector3(*hi)
    writer = copc.FileWriter(out, cfg)
    order = np.arange(len(x))
    level = np.where(order % 8 == 0, 0, np.where(order % 8 < 3, 1, 2))
    nodes: dict = {}
    for i in order:
        cells = 2 ** int(level[i])
        key = tuple(int(min(cells - 1, (v - (c - half)) // (2 * half / cells)))
                    for v, c in zip((x[i], y[i], z[i]), center, strict=True))  # fmt: skip
        nodes.setdefault((int(level[i]), *key), []).append(i)
    for key in sorted(nodes):
        pts = copc.Points(writer.copc_config.las_header)
        for i in nodes[key]:
            p = pts.CreatePoint()
            p.x, p.y, p.z = float(x[i]), float(y[i]), float(z[i])
            for k, v in fields.items():
                setattr(p, k, int(v[i]))
            pts.AddPoint(p)
        writer.AddNode(copc.VoxelKey(*key), pts)
    writer.Close()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
