"""The one numba configuration of tinbuild, and the plain-Python path of its kernels.

Every kernel is a :class:`Kernel`: a Python function that runs either compiled, with
``njit(cache=True, nogil=True)``, or as the plain Python function it is. ``fastmath`` is never
used: the exact predicates rely on IEEE-754 round-to-nearest and on the compiler not
re-associating floating-point operations; plain Python does the same operations in the same
order on the same doubles, so both paths give the same bits (tests/test_python_kernels.py).

numba is imported when a kernel first runs compiled, not before: a small job (up to about a
thousand points, a small grid) runs the kernels as plain Python and never imports numba, never
loads a cached kernel and never compiles one (:func:`python_for`). The pipeline chooses per
step.
``TINBUILD_KERNELS=numba`` or ``=python`` forces one path for the whole process.

The first run in a fresh environment compiles the kernels it uses (later runs load them from
numba's cache: ``__pycache__`` next to the sources, or ``NUMBA_CACHE_DIR``). When that happens,
one record at level :data:`NOTICE` on the ``tinbuild`` logger says so, once per process (the
command prints it unless ``-q``); a run that loads every kernel from the cache says nothing.
"""

import contextlib
import functools
import logging
import os
import sys
import threading
import types

import numpy as np

_local = threading.local()
_lock = threading.Lock()
_njit = None  # numba.njit once numba is imported

#: ``TINBUILD_KERNELS``: ``auto`` (the pipeline chooses by size), ``numba`` or ``python``.
FORCED = os.environ.get("TINBUILD_KERNELS", "auto").strip().lower() or "auto"
if FORCED not in ("auto", "numba", "python"):
    FORCED = "auto"


def _load_numba_registries() -> None:
    """Load numba's typing and lowering registries now, without importing scipy.linalg.

    Every process pays this once, at its first compiled kernel (compiled or loaded from the
    cache). numba.np.arraymath imports scipy.linalg (0.2-0.4 s) only to decide whether
    np.correlate and np.convolve call BLAS or a plain loop; no kernel of tinbuild uses them, so
    that import is refused while the registries load (both functions then use the loop).
    numba's linear algebra (np.dot, np.linalg) still imports scipy itself when a kernel uses it.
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


def _numba():
    """numba's ``njit``, importing numba and installing the compile notice the first time."""
    global _njit
    if _njit is None:
        with _lock:
            if _njit is None:
                from numba import njit
                from numba.core import event

                _load_numba_registries()
                notice = type("CompileNotice", (_CompileNotice, event.Listener), {})
                event.register("numba:compile", notice())
                _njit = njit
    return _njit


def numba_loaded() -> bool:
    """True once a kernel has run compiled in this process (numba is imported)."""
    return _njit is not None


class Kernel:
    """A kernel: called from Python it runs compiled (numba) or as plain Python, as the
    calling thread's mode says (:func:`python_kernels`); called from another compiled kernel
    it is numba's dispatcher (``_numba_type_``), or inlined there (``targetoptions``)."""

    def __init__(self, py_func, options):
        functools.update_wrapper(self, py_func)
        self.py_func = py_func
        #: numba's options; numba's inliner reads ``inline`` from here
        self.targetoptions = dict(options)
        self._dispatcher = None
        self._python = None

    def python_function(self):
        """The kernel as plain Python, calling the other kernels as plain Python directly
        (without this class in between): the same code object over a copy of its module's
        globals in which every kernel is its plain-Python function. The globals are those of
        the first call, as numba freezes them at compile time."""
        if self._python is None:
            with _lock:
                _python_of(self)
        return self._python

    def __call__(self, *args, **kwargs):
        python = getattr(_local, "python", None)
        if python if python is not None else FORCED == "python":
            f = self._python
            if f is None:
                f = self.python_function()
            with np.errstate(**PYTHON_ERRSTATE):
                return _as_compiled_returns(f(*args, **kwargs))
        if _unbound:
            _bind_externals()
        d = self._dispatcher
        if d is None:
            d = self.dispatcher()
        return d(*args, **kwargs)

    def dispatcher(self):
        """numba's dispatcher of this kernel (made the first time; nothing compiled yet)."""
        if self._dispatcher is None:
            njit = _numba()
            with _lock:
                if self._dispatcher is None:
                    options = dict(self.targetoptions)
                    cache = options.pop("cache", False)
                    d = njit(**options)(self.py_func)
                    if cache:  # the shipped entries first, then numba's cache (_shipped)
                        from tinbuild._shipped import KernelCache

                        d._cache = KernelCache(self.py_func)
                    self._dispatcher = d
        return self._dispatcher

    @property
    def _numba_type_(self):
        from tinbuild._shipped import KernelType

        return KernelType(self.dispatcher())

    def __getattr__(self, name):
        # numba's attributes (signatures, stats, _cache, ...), from the dispatcher
        if name.startswith("__") or name in ("py_func", "targetoptions", "_dispatcher", "_python"):
            raise AttributeError(name)
        return getattr(self.dispatcher(), name)

    def __repr__(self) -> str:
        return f"<tinbuild kernel {self.__module__}.{self.__qualname__}>"

    def __reduce__(self):
        # pickled by name, as functions are (a process pool or a Dask worker imports it)
        return (_kernel_named, (self.__module__, self.__qualname__))


class ExternalKernel(Kernel):
    """A kernel that compiled kernels call by name instead of linking its code into theirs
    (:func:`jit_external`). Called from Python it is an ordinary kernel."""

    def __init__(self, py_func, signature: str):
        super().__init__(py_func, {"cache": True, "nogil": True})
        self.signature = signature
        #: the symbol its C-callable compiled function is registered under with LLVM
        self.symbol = f"{py_func.__module__}.{py_func.__qualname__}"
        self._cfunc = None
        with _lock:
            _unbound.append(self)

    @property
    def _numba_type_(self):
        from numba.core import sigutils
        from numba.core import types as numba_types

        self.bind()
        args, ret = sigutils.normalize_signature(self.signature)
        return numba_types.ExternalFunction(self.symbol, ret(*args))

    def bind(self):
        """Compile (or load) the C-callable function and register its symbol with LLVM, so
        that compiled kernels, compiled now or loaded from a cache, call it."""
        if self._cfunc is not None:
            return self._cfunc
        _numba()
        from numba.core.compiler_lock import global_compiler_lock

        # numba's lock (reentrant: compiling the function types the kernels it calls, and
        # they may be external too), taken first as every compile takes it
        with global_compiler_lock:
            if self._cfunc is None:
                import llvmlite.binding as ll
                from numba.core import sigutils
                from numba.core.ccallback import CFunc

                from tinbuild._shipped import KernelCache

                sig = sigutils.normalize_signature(self.signature)
                cf = CFunc(self.py_func, sig, locals={}, options={"nogil": True})
                cf._cache = KernelCache(self.py_func)
                cf.compile()
                ll.add_symbol(self.symbol, cf.address)
                self._cfunc = cf
                with _lock:
                    if self in _unbound:
                        _unbound.remove(self)
        return self._cfunc


#: The external kernels whose symbols are not registered yet: every compiled call from Python
#: registers them first (a kernel loaded from a cache resolves them when it is loaded).
_unbound: list = []


def _bind_externals() -> None:
    for kernel in list(_unbound):
        kernel.bind()


def _kernel_named(module: str, qualname: str) -> "Kernel":
    import importlib

    value = importlib.import_module(module)
    for part in qualname.split("."):
        value = getattr(value, part)
    return value


def _as_compiled_returns(value):
    """What a compiled kernel returns for what its Python function returned: numba returns
    numpy scalars as Python ones (np.int64 -> int, np.float64 -> float, np.bool_ -> bool),
    also inside a returned tuple; arrays are arrays both ways."""
    if isinstance(value, tuple):
        return tuple(_as_compiled_returns(v) for v in value)
    item = getattr(value, "item", None)
    if item is not None and getattr(value, "ndim", 1) == 0:
        return item()
    return value


#: numpy's floating-point error handling while a kernel runs as Python: silent, as compiled
#: (numba wraps integers and gives inf and NaN without a warning; tests make overflow raise).
PYTHON_ERRSTATE = {"all": "ignore"}

_python_modules: dict = {}  # id of a module's globals -> their plain-Python copy


def _python_globals(module_globals: dict) -> dict:
    """A module's globals with every kernel replaced by its plain-Python function (made on
    first use, module by module; the caller holds ``_lock``)."""
    key = id(module_globals)
    g = _python_modules.get(key)
    if g is None:
        g = _python_modules[key] = dict(module_globals)
        for name, value in list(g.items()):
            if isinstance(value, Kernel):
                g[name] = _python_of(value)
    return g


def _python_of(kernel: "Kernel"):
    if kernel._python is None:
        f = kernel.py_func
        g = _python_globals(f.__globals__)
        pf = types.FunctionType(f.__code__, g, f.__name__, f.__defaults__, f.__closure__)
        pf.__kwdefaults__ = f.__kwdefaults__
        kernel._python = pf
    return kernel._python


def jit(py_func):
    """A kernel: ``njit(cache=True, nogil=True)`` when compiled."""
    return Kernel(py_func, {"cache": True, "nogil": True})


def jit_inline(py_func):
    """A tiny helper kernel, inlined into its compiled callers at numba's IR level: it is then
    typed with the caller instead of being compiled (and cached) once per argument-type
    combination, which cuts the cold-cache compile time."""
    return Kernel(py_func, {"cache": True, "nogil": True, "inline": "always"})


def jit_external(signature: str):
    """A large kernel on a rarely taken path (the exact predicates behind their filters),
    compiled once, as a C-callable function of this ``signature`` (scalars only, e.g.
    ``"float64(float64, float64)"``), and called by name from the compiled kernels that use
    it: its code is not linked into each of them, so LLVM does not optimise and generate it
    again for every caller (issue 23: most of the cold compile's time). The same bits either
    way: the same operations, only not inlined."""

    def make(py_func):
        return ExternalKernel(py_func, signature)

    return make


@contextlib.contextmanager
def python_kernels(on: bool = True, *, chosen: bool = False):
    """Run the kernels this thread calls as plain Python (``on``) or compiled, inside the
    block (``TINBUILD_KERNELS`` overrides, unless the caller ``chosen`` explicitly)."""
    if FORCED != "auto" and not chosen:
        on = FORCED == "python"
    before = getattr(_local, "python", None)
    _local.python = bool(on)
    try:
        yield
    finally:
        _local.python = before


def chosen_kernels(points: int = 0, cells: int = 0):
    """The thread's mode as it is when a caller (the pipeline) chose it; else, for a call from
    the Python API, plain Python when the work is small and numba is not loaded
    (:func:`python_for`)."""
    if getattr(_local, "python", None) is not None:
        return contextlib.nullcontext()
    return python_kernels(python_for(points=points, cells=cells))


def auto_kernels(fn):
    """``fn(points, ...)`` under :func:`chosen_kernels` for ``len(points)`` points."""

    @functools.wraps(fn)
    def chosen(points, *args, **kwargs):
        try:
            n = len(points)
        except TypeError:
            n = 1 << 62
        with chosen_kernels(points=n):
            return fn(points, *args, **kwargs)

    return chosen


def running_python() -> bool:
    """True when this thread runs the kernels as plain Python."""
    python = getattr(_local, "python", None)
    return python if python is not None else FORCED == "python"


#: The most work of a step run as plain Python while numba is not loaded. Importing numba and
#: loading the cached kernels of a job costs 0.7-1.0 s of CPU; plain Python costs about 1 ms a
#: point (the sweep, the flips and the GeoPackage pages) and 8 us a DEM cell, so these sizes
#: are about where the two meet (measured on the 2-core project machine, 2026-12-17).
PYTHON_POINTS = 1_000
PYTHON_CELLS = 60_000


def python_for(points: int = 0, cells: int = 0) -> bool:
    """Whether a step of this size should run its kernels as plain Python: when it is small
    and numba is not loaded yet (once it is, the compiled kernels are cheaper), unless
    ``TINBUILD_KERNELS`` forces a path."""
    if FORCED != "auto":
        return FORCED == "python"
    return not numba_loaded() and points <= PYTHON_POINTS and cells <= PYTHON_CELLS


_threads = None


def threads() -> int:
    """Threads the parallel kernels use: :func:`set_threads`, else ``NUMBA_NUM_THREADS``, else
    the CPUs this process may run on."""
    if _threads is not None:
        return _threads
    env = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if env.isdigit() and int(env) >= 1:
        return int(env)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def set_threads(n: int | None) -> None:
    """Set the threads of the parallel kernels (None: back to the default)."""
    global _threads
    _threads = None if n is None else max(1, int(n))


def carry(fn):
    """``fn``, to run in another thread with this thread's kernel mode (compiled or Python)."""
    mode = getattr(_local, "python", None)
    if mode is None:
        return fn

    @functools.wraps(fn)
    def in_this_mode(*args, **kwargs):
        before = getattr(_local, "python", None)
        _local.python = mode
        try:
            return fn(*args, **kwargs)
        finally:
            _local.python = before

    return in_this_mode


def in_parallel(fn, tasks, workers: int | None = None) -> list:
    """``[fn(*t) for t in tasks]``, on up to ``workers`` threads (default :func:`threads`) when
    the kernels run compiled (they release the GIL); in this thread when they run as Python."""
    tasks = list(tasks)
    n = min(len(tasks), workers or threads())
    if n <= 1 or running_python():
        return [fn(*t) for t in tasks]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(n, thread_name_prefix="tinbuild-kernel") as pool:
        return list(pool.map(lambda t: fn(*t), tasks))


#: The level of the compile notice: above INFO, below WARNING (it is not a warning, and it is
#: not collected as one).
NOTICE = 25

#: Rough cold-compile seconds (CPU) of each module's kernels on the 2-core project machine:
#: their own compile time in ``benchmarks/bench_compile.py`` (a 20,000-point CSV -> TIN .gpkg,
#: then its DEM; loaded machine, 2026-12-17), rounded; the modules that job does not use keep
#: older estimates. That job's modules add up to about 55 s (it measured 55-66 s of CPU); its
#: notice says about 40 s: it adds those of the modules that have nothing cached, the engine's
#: (always needed, imported for the estimate) and the others already imported (the reader's;
#: the writers' and the zipper's come later).
COMPILE_SECONDS = {
    "tinbuild.io.read.text": 6.0,
    "tinbuild.kernels.sort": 8.0,
    "tinbuild.kernels.predicates": 9.0,
    "tinbuild.kernels.flips": 5.0,
    "tinbuild.kernels.sweep": 9.0,
    "tinbuild.kernels.ties": 4.0,
    "tinbuild.kernels.edges": 1.0,
    "tinbuild.kernels.raster": 10.0,
    "tinbuild.io.write.gpkg": 6.0,
    "tinbuild.io.write.shapefile": 3.0,
    "tinbuild.io.write.numtext": 3.0,
    "tinbuild.kernels.merge": 6.0,
    "tinbuild.kernels.strips": 3.0,
    "tinbuild.kernels.constrain": 14.0,
    "tinbuild.kernels.contours": 5.0,
    "tinbuild.kernels.trim": 2.0,
    "tinbuild.kernels.locate": 2.0,
    "tinbuild.kernels.verify": 2.0,
    "tinbuild.kernels.certify": 2.0,
    "tinbuild.kernels.cells": 3.0,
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
        paths = getattr(getattr(value, "_cache", None), "index_paths", None)
        if py_func is not None and py_func.__module__ == module.__name__ and paths:
            indexes.extend(paths())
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


class _CompileNotice:
    """Says once that tinbuild's kernels are being compiled (numba's compile event fires only
    when a signature is not in the cache). Made a numba event listener when numba is
    imported."""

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
