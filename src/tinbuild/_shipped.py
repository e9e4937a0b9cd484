"""Where the compiled kernels are looked for and kept: the ones shipped with the install first,
then numba's own cache.

Building the wheel compiles every kernel (:mod:`tinbuild._warm`) into the package's
``_compiled`` folder, one sub-folder per source folder (``_compiled/kernels/``,
``_compiled/io/``), with numba's file names. numba (>= 0.68) stamps an entry with the content
hash of its source file, not its modification time, so the entries stay valid wherever pip puts
the files. Each kernel's dispatcher gets a :class:`KernelCache` (``tinbuild._jit``), which

- loads an entry from ``_compiled`` when it holds one for the signature on this CPU (the key
  is numba's: signature, CPU name and features, bytecode; plus the numpy version here), even
  when that folder is read-only (a root-owned venv read by another user);
- else loads it from, and saves a new one to, the place numba would have used:
  ``NUMBA_CACHE_DIR`` when set, else ``__pycache__`` next to the source when writable, else
  the user's cache folder (``~/.cache/numba``); nothing is saved when none is writable (numba
  itself would refuse to cache at all).

numba's in-tree locator does the first part only when the package folder is writable, and
its user-wide one does not read the package folder at all, hence this class.
"""

from __future__ import annotations

import contextlib
import os
import sys

import numba
import numba.core.datamodel.models
import numba.core.types
import numpy as np
from numba.core import caching

ROOT = os.path.dirname(os.path.abspath(__file__))
#: The shipped entries: filled when the wheel is built, read-only afterwards.
SHIPPED = os.path.join(ROOT, "_compiled")

_into: str | None = None  # the warm-up's folder (build time): entries are written there


def ship_into(folder: str | None) -> None:
    """Write new entries into ``folder`` instead of numba's cache (the warm-up; before any
    kernel's dispatcher is made)."""
    global _into
    _into = folder


def cpu() -> str:
    """The CPU numba compiles for here (the entries are keyed by it)."""
    import llvmlite.binding as ll
    from numba.core import config

    return config.CPU_NAME or ll.get_host_cpu_name()


def versions() -> dict:
    import llvmlite

    return {"numba": numba.__version__, "llvmlite": llvmlite.__version__,
            "numpy": np.__version__, "python": sys.version.split()[0]}  # fmt: skip


def _relative(py_file: str) -> str:
    """The source file's folder inside the package (``kernels``, ``io``, ``.``)."""
    return os.path.relpath(os.path.dirname(os.path.abspath(py_file)), ROOT)


class _ShippedLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """``_compiled/<folder>`` (or the warm-up's folder): read, never checked for writing."""

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = os.path.join(_into or SHIPPED, _relative(py_file))

    def get_cache_path(self):
        return self._cache_path

    @classmethod
    def from_function(cls, py_func, py_file):
        if not os.path.exists(py_file):
            return None
        return cls(py_func, py_file)


class _ShippedImpl(caching.CompileResultCacheImpl):
    _locator_classes = [_ShippedLocator]


#: What else keys an entry: numba's typing of numpy functions follows the numpy version.
_NUMPY = ("numpy", ".".join(np.__version__.split(".")[:2]))


class KernelCache(caching.FunctionCache):
    """A kernel's cache: the shipped entries first, then numba's writable cache (see the
    module's docstring)."""

    def __init__(self, py_func):
        self._name = repr(py_func)
        self._py_func = py_func
        shipped = _ShippedImpl(py_func)
        stamp = shipped.locator.get_source_stamp()
        base = shipped.filename_base
        self._shipped = None
        if _into:
            impl = shipped
            os.makedirs(shipped.locator.get_cache_path(), exist_ok=True)
        else:
            path = shipped.locator.get_cache_path()
            if os.path.isdir(path):
                self._shipped = caching.IndexDataCacheFile(path, base, stamp)
            try:
                impl = caching.CompileResultCacheImpl(py_func)  # numba's locators
            except RuntimeError:  # no writable place: load only
                impl = None
        self._impl = impl or shipped
        self._writable = impl is not None
        self._cache_path = self._impl.locator.get_cache_path()
        self._cache_file = caching.IndexDataCacheFile(self._cache_path, base, stamp)
        self.enable()

    def index_paths(self) -> list:
        """The index files this kernel's entries are looked for in."""
        files = [f for f in (self._shipped, self._cache_file) if f is not None]
        return [f._index_path for f in files]

    def _index_key(self, sig, codegen):
        return super()._index_key(sig, codegen) + (_NUMPY,)

    def _load_overload(self, sig, target_context):
        if not self._enabled:
            return None
        key = self._index_key(sig, target_context.codegen())
        for f in (self._shipped, self._cache_file):
            if f is None:
                continue
            try:
                data = f.load(key)
                if data is not None:
                    return self._impl.rebuild(target_context, data)
            except Exception:  # a damaged or foreign entry: as if absent (numba compiles)
                pass
        return None

    def _save_overload(self, sig, data):
        if not (self._enabled and self._writable and self._impl.check_cachable(data)):
            return
        try:
            self._impl.locator.ensure_cache_path()
        except OSError:
            return
        key = self._index_key(sig, data.codegen)
        payload = self._impl.reduce(data)
        if _into:  # the warm-up's processes write one folder at once: one writer an index
            with _locked(self._cache_file._index_path + ".lock"):
                self._cache_file.save(key, payload)
        else:
            self._cache_file.save(key, payload)


@contextlib.contextmanager
def _locked(path: str):
    """An exclusive lock on ``path`` (created) while the block runs: numba's save reads the
    index, picks a data file's number and writes the index back, so two processes adding
    entries to one index at once would lose one, or share a number."""
    import fcntl

    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class KernelType(numba.core.types.Dispatcher):
    """The numba type of a kernel called from another compiled kernel: numba's dispatcher type,
    except that constant arguments are typed as their plain types (``int64``, not
    ``Literal[int](4)``). numba would otherwise compile the callee once per distinct constant
    (the shapefile writer's ``_put_int32`` six times, one per header offset); LLVM still sees
    the constants once the callee is inlined, so the code is the same."""

    def get_call_type(self, context, args, kws):
        unliteral = numba.core.types.unliteral
        args = tuple(unliteral(a) for a in args)
        kws = {k: unliteral(v) for k, v in kws.items()}
        return super().get_call_type(context, args, kws)


numba.core.datamodel.models.register_default(KernelType)(numba.core.datamodel.models.OpaqueModel)
