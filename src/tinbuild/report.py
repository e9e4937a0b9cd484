"""The report of a run (``Result.report``, the ``--report FILE.json`` of the command): what a run
read, built and wrote.

The report is written atomically (a temporary file in the target folder, renamed at the end), so
a failed or interrupted run never leaves a half-written report, and an existing report is only
replaced when the whole new one is on disk.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

#: Bumped when a key of the report changes meaning or disappears. 2: ``max_edge``,
#: ``options.max_edge`` and ``counts.trimmed_max_edge`` are the new ``--max-edge`` (every triangle
#: with a long side); the old peel from the outside is ``concavity`` (section, option and count).
REPORT_VERSION = 2

PHASES = ("read", "sort", "sweep", "flips", "trim", "attributes", "rasterize", "write", "total")
#: Phases timed only when their option is given (``volume``: with ``--base``).
OPTIONAL_PHASES = ("verify", "volume")


def _plain(value: Any) -> Any:
    """Turn numpy scalars/arrays and non-finite floats into what JSON can hold."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return _plain(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def report_text(report: dict) -> str:
    """The report as indented JSON text (non-finite numbers become null)."""
    return json.dumps(_plain(report), indent=2, allow_nan=False) + "\n"


def write_report(path: str, report: dict, *, overwrite: bool = True) -> None:
    """Write ``report`` as indented JSON to ``path``, atomically (:mod:`tinbuild.io.write.atomic`:
    a temporary file in the target folder, renamed at the end, removed on any error)."""
    from tinbuild.io.write.atomic import atomic_output

    text = report_text(report)
    with atomic_output(path, overwrite=overwrite) as target:
        with open(target.tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())


def _crs_entry(crs) -> dict | None:
    if crs is None:
        return None
    from tinbuild.crs import crs_label

    return {
        "label": crs_label(crs),
        "name": crs.name,
        "epsg": crs.to_epsg(),
        "wkt": crs.to_wkt(),
    }


def _value_entry(result) -> dict | None:
    """What the surface (DEM, contours, the triangles' attributes) is of: None for z, else the
    ``value`` given, the field each input gave it from and its range over the TIN's points."""
    if result.job.value is None:
        return None
    import numpy as np

    z = result.surface.points[:, 2]
    z = z[np.isfinite(z)]
    return {
        "name": result.job.value,
        "fields": list(result.cloud.value_fields),
        "min": float(z.min()) if z.size else None,
        "max": float(z.max()) if z.size else None,
    }


def build_report(result) -> dict:
    """The report document of one run (the README's --report section lists every key).

    ``result.seconds`` holds the phases the pipeline timed itself (read, trim, attributes, write,
    total); sort, sweep and flips come from ``tin.stats``.
    """
    job, cloud, tin, keep = result.job, result.cloud, result.tin, result.keep
    trim_report, outputs, seconds = result.trim_report, result.outputs, result.seconds
    stats = tin.stats.as_dict()
    n_read = int(cloud.n_points)
    n_triangles = int(len(tin.triangles))
    kept = n_triangles if keep is None else int(keep.sum())
    phases = {
        "read": seconds.get("read"),
        "sort": stats["seconds_sort"],
        "sweep": stats["seconds_sweep"],
        "flips": stats["seconds_flips"],
        "trim": seconds.get("trim", 0.0),
        "attributes": seconds.get("attributes", 0.0),
        "rasterize": seconds.get("rasterize", 0.0),
        "write": seconds.get("write", 0.0),
        "total": seconds.get("total"),
    }
    for name in OPTIONAL_PHASES:
        if name in seconds:
            phases[name] = seconds[name]
    simplified = getattr(result, "simplified", None)
    if simplified is not None:
        phases["simplify"] = seconds.get("simplify")
    removed = {
        name: 0 if trim_report is None else int(getattr(trim_report, "removed_" + name))
        for name in ("concavity", "max_edge", "clip")
    }
    lengths = {}
    for name in ("max_edge", "concavity"):
        value = None if trim_report is None else getattr(trim_report, name)
        auto = value is not None and bool(getattr(trim_report, name + "_auto"))
        lengths[name] = None if value is None else {"value": value, "auto": auto}
    from tinbuild import __version__

    return {
        "report_version": REPORT_VERSION,
        "tinbuild_version": __version__,
        "inputs": [p if p == "-" else os.path.abspath(p) for p in cloud.sources],
        "outputs": [{**o, "path": os.path.abspath(o["path"])} for o in outputs],
        "crs": _crs_entry(cloud.crs),
        "options": {
            "duplicates": job.duplicates,
            "tolerance": job.tolerance,
            "max_edge": job.max_edge,
            "concavity": job.concavity,
            "clip": job.clip,
            "classes": job.classes if job.classes in (None, "all") else list(job.classes),
            "returns": job.returns,
            "skip_bad_rows": job.skip_bad_rows,
            "verify": job.verify,
            "value": job.value,
            "flatten": job.flatten,
            "flatten_z": job.flatten_z,
            "base": job.base,
            "volume_areas": job.volume_areas,
            "band": job.band,
            "z_tolerance": job.z_tolerance,
            "max_points": job.max_points,
        },
        "counts": {
            "input_rows": n_read + int(cloud.n_bad_rows) + int(cloud.n_filtered),
            "bad_rows_skipped": int(cloud.n_bad_rows),
            "class_filtered": int(cloud.n_filtered),
            "points_read": n_read,
            "duplicates_merged": int(
                tin.n_duplicates if simplified is None else simplified.duplicates_merged
            ),
            "points": int(stats["points"]),
            "hull_vertices": int(stats["hull_vertices"]),
            "edges": int(stats["edges"]),
            "triangles": n_triangles,
            "trimmed_concavity": removed["concavity"],
            "trimmed_max_edge": removed["max_edge"],
            "trimmed_clip": removed["clip"],
            "triangles_written": kept,
        },
        "value": _value_entry(result),
        "flatten": None if result.flatten is None else result.flatten.as_dict(),
        "volume": None if result.volume is None else result.volume.as_dict(),
        "simplify": None if simplified is None else simplified.as_dict(),
        "max_edge": lengths["max_edge"],
        "concavity": lengths["concavity"],
        "breaklines": {
            "hard_files": list(job.breaklines),
            "soft_files": list(job.soft_breaklines),
            "z": job.breakline_z,
            "segments": stats.get("segments_in", 0),
            "zero_length_dropped": stats.get("segments_zero_length", 0),
            "constrained_edges": stats.get("constrained_edges", 0),
            "split_at_points": stats.get("segment_splits_at_points", 0),
            "overlaps_merged": stats.get("segment_overlaps", 0),
            "crossing_points": stats.get("crossing_points", 0),
            "crossings_on_points": stats.get("crossings_on_points", 0),
            "crossed_edge_flips": stats.get("constraint_crossed_flips", 0),
            "seconds": stats.get("seconds_constrain", 0.0),
        },
        "comparisons_per_point": {
            "min": stats["comparisons_min"],
            "max": stats["comparisons_max"],
            "avg": stats["comparisons_avg"],
            "total": stats["comparisons_total"],
        },
        "flip_tests": stats["flip_tests"],
        "flips": stats["flips"],
        "legalize": stats["legalize"],
        "verified": bool(job.verify),
        "seconds": phases,
        "warnings": list(result.warnings),
    }
