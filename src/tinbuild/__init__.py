"""tinbuild: exact Delaunay TINs and DEMs from scattered elevation points.

Public API: :func:`triangulate`, :class:`Tin` and the typed errors of :mod:`tinbuild.errors`.
The heavy modules (numba kernels, GDAL bindings) are imported lazily, on first use, so that
``import tinbuild`` and ``tinbuild --help`` stay instant.
"""

from tinbuild.errors import (
    CRSError,
    DegenerateInputError,
    DuplicatePointError,
    InputError,
    OutputError,
    TinbuildError,
    VerificationError,
)

__version__ = "0.1.0"

_LAZY = {
    "triangulate": "tinbuild.tin",
    "Tin": "tinbuild.tin",
}

__all__ = [
    "CRSError",
    "DegenerateInputError",
    "DuplicatePointError",
    "InputError",
    "OutputError",
    "Tin",
    "TinbuildError",
    "VerificationError",
    "__version__",
    "triangulate",
]


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'tinbuild' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
