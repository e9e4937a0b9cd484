"""The one numba configuration of tinbuild.

Every kernel is compiled with ``njit(cache=True, nogil=True)``. ``fastmath`` is never used: the
exact predicates rely on IEEE-754 round-to-nearest and on the compiler not re-associating
floating-point operations.

The first run in a fresh environment compiles the kernels it uses (later runs load them from
numba's cache: ``__pycache__`` next to the sources, or ``NUMBA_CACHE_DIR``). When that happens,
one record at level :data:`NOTICE` on the ``tinbuild`` logger says so, once per process (the
command prints it unless ``-q``); a run that loads every kernel from the cache says nothing.
"""

import logging
import os
import sys

from numba import njit
from numba.core import event


def _load_numba_registries() -> None:
    """Load numba's typing and lowering registries now, without importing scipy.linalg.

    Every process pays this once, at its first kernel (compiled or loaded from the cache).
    numba.np.arraymath imports scipy.linalg (0.2-0.4 s) only to decide whether np.correlate and
    np.convolve call BLAS or a plain loop; no kernel of tinbuild uses them, so that import is
    refused while the registries load (both functions then use the loop). numba's linear
    algebra (np.dot, np.linalg) still imports scipy itself when a kernel uses it.
    """
    from numba.core.registry import cpu_target

    name = "scipy.linalg.cython_blas"
    refuse = name not in sys.modules and "numba.np.arraymath" not in sys.modules
    if refuse:
        sys.modules[name] = None  # import -> ImportError
    try:
        cpu_target.target_context.refresh()
    finally:
        if refuse and sys.modules.get(name, 0) is None:
            del sys.modules[name]


_load_numba_registries()

jit = njit(cache=True, nogil=True)

# Tiny helpers are inlined into their callers at numba's IR level: they are then typed with the
# caller instead of being compiled (and cached) once per argument-type combination, which cuts
# the cold-cache compile time.
jit_inline = njit(cache=True, nogil=True, inline="always")

#: The level of the compile notice: above INFO, below WARNING (it is not a warning, and it is
#: not collected as one).
NOTICE = 25

#: Rough cold-compile seconds (CPU) of each module's kernels on the 2-core project machine. The
#: quick start (a text file to a GeoPackage, 155 points) measured 47 s of CPU in a fresh venv on
#: 2026-12-17; its modules here add up to about 40 s. The notice adds those of the modules that
#: have nothing cached: the engine's (always needed, imported for the estimate) and the others
#: already imported.
COMPILE_SECONDS = {
    "tinbuild.io.text": 5.0,
    "tinbuild.kernels.sort": 4.0,
    "tinbuild.kernels.predicates": 10.0,
    "tinbuild.kernels.flips": 5.0,
    "tinbuild.kernels.sweep": 7.0,
    "tinbuild.kernels.ties": 2.0,
    "tinbuild.kernels.raster": 15.0,
    "tinbuild.io.gpkg": 7.0,
    "tinbuild.io.shapefile": 3.0,
    "tinbuild.io.numtext": 3.0,
    "tinbuild.kernels.merge": 7.0,
    "tinbuild.kernels.strips": 3.0,
    "tinbuild.kernels.constrain": 14.0,
    "tinbuild.kernels.contours": 5.0,
    "tinbuild.kernels.trim": 2.0,
    "tinbuild.kernels.locate": 2.0,
    "tinbuild.kernels.verify": 2.0,
    "tinbuild.kernels.certify": 2.0,
}

#: The kernels every triangulation compiles (merge and strips only from 20,000 points).
ENGINE_MODULES = (
    "tinbuild.kernels.sort",
    "tinbuild.kernels.predicates",
    "tinbuild.kernels.flips",
    "tinbuild.kernels.sweep",
    "tinbuild.kernels.ties",
)

log = logging.getLogger("tinbuild")


def _not_cached(module) -> bool:
    """True when no kernel of the module has a cache index yet (a few stat calls)."""
    indexes = []
    for value in vars(module).values():
        py_func = getattr(value, "py_func", None)
        cache_file = getattr(getattr(value, "_cache", None), "_cache_file", None)
        if py_func is not None and py_func.__module__ == module.__name__ and cache_file:
            indexes.append(cache_file._index_path)
    return bool(indexes) and not any(os.path.exists(p) for p in indexes)


def compile_estimate() -> float:
    """Seconds the kernels of the engine and of the other imported modules without a cache
    entry take to compile."""
    import importlib

    for name in ENGINE_MODULES:
        if name not in sys.modules:
            importlib.import_module(name)  # (defines its kernels; compiles nothing)
    return sum(
        seconds
        for name, seconds in COMPILE_SECONDS.items()
        if name in sys.modules and _not_cached(sys.modules[name])
    )


class _CompileNotice(event.Listener):
    """Says once that tinbuild's kernels are being compiled (numba's compile event fires only
    when a signature is not in the cache)."""

    def __init__(self):
        self.said = False

    def on_start(self, ev):
        if self.said:
            return
        dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        if not module.startswith("tinbuild."):
            return
        self.said = True
        seconds = max(compile_estimate(), 5.0)
        log.log(
            NOTICE,
            "compiling tinbuild's kernels once (about %d s; later runs load them from the cache)",
            5 * round(seconds / 5),
        )

    def on_end(self, ev):
        pass


event.register("numba:compile", _CompileNotice())
