"""tinbuild: exact Delaunay TINs and DEMs from scattered elevation points.

Public API: :class:`Job` and :func:`run` (the whole pipeline, as the command runs it; ``run``
returns a :class:`Result`), :func:`triangulate` and :class:`Tin` (the engine, breaklines included),
:func:`read_points`, :func:`write_tin`, :class:`GridSpec`, :func:`rasterize` and
:func:`write_dem`, :func:`contour_lines`, :func:`write_landxml`, :func:`write_mesh`,
:func:`write_dxf`, :func:`simplify` (a TIN of few points within a vertical tolerance), and
the typed errors of :mod:`tinbuild.errors`.
The heavy modules (numba kernels, GDAL bindings) are imported lazily, on first use, so that
``import tinbuild`` and ``tinbuild --help`` stay instant.
"""

from tinbuild.errors import (
    Cancelled,
    CRSError,
    DegenerateInputError,
    DuplicatePointError,
    InputError,
    OutputError,
    ParameterError,
    TinbuildError,
    VerificationError,
)

__version__ = "0.1.0"

_LAZY = {
    "Job": "tinbuild.job",
    "run": "tinbuild.pipeline",
    "Result": "tinbuild.pipeline",
    "triangulate": "tinbuild.tin",
    "Tin": "tinbuild.tin",
    "rasterize": "tinbuild.rasterize",
    "GridSpec": "tinbuild.grid",
    "write_dem": "tinbuild.io.write.raster_out",
    "write_tin": "tinbuild.io.write.vector_out",
    "read_points": "tinbuild.io.read.readers",
    "contour_lines": "tinbuild.contours",
    "write_landxml": "tinbuild.io.write.landxml",
    "write_mesh": "tinbuild.io.write.mesh",
    "write_dxf": "tinbuild.io.write.dxf",
    "simplify": "tinbuild.simplification",
}

__all__ = [
    "CRSError",
    "Cancelled",
    "GridSpec",
    "DegenerateInputError",
    "DuplicatePointError",
    "InputError",
    "Job",
    "OutputError",
    "ParameterError",
    "Result",
    "Tin",
    "TinbuildError",
    "VerificationError",
    "__version__",
    "contour_lines",
    "rasterize",
    "read_points",
    "run",
    "simplify",
    "triangulate",
    "write_dem",
    "write_dxf",
    "write_landxml",
    "write_mesh",
    "write_tin",
]


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'tinbuild' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
