"""GDAL's write failures that are not exceptions: collected during a write, checked after it.

GDAL reports many failures through its error handler only, not as an error code the caller
sees: a GeoTIFF whose blocks cannot be written when the dataset is closed (a full disk) is
closed by rasterio "successfully", the file cut short, while libtiff prints
``_tiffWriteProc: No space left on device`` once per block on standard error. So a raster
writer wraps its writes *and the close* in :func:`gdal_errors`, and checks the file with
:func:`verify_raster` before it is renamed into place:

>>> with atomic_output("dem.tif") as target:  # doctest: +SKIP
...     with gdal_errors(target.final):
...         with rasterio.open(target.tmp, "w", **profile) as ds:
...             ds.write(z, 1)
...     verify_raster(target.tmp, width, height, 1, name=target.final)

How the errors are seen. rasterio (1.3 and later) installs a GDAL error handler that sends
every ``CE_Failure`` to Python's logging, as the INFO record ``"GDAL signalled an error:
err_no=%r, msg=%r"`` of the loggers ``rasterio._env`` and ``rasterio._err`` (CE_Fatal as
CRITICAL); :func:`gdal_errors` listens to them, for its own thread only. libtiff's own
messages (which bypass GDAL) go through libtiff's process-wide error handler, which
:func:`gdal_errors` replaces for the duration (found in rasterio's bundled libtiff through
ctypes; skipped where it cannot be found): they are recorded instead of printed.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import threading
import warnings
from collections.abc import Iterator

from tinbuild.errors import OutputError
from tinbuild.io.write.atomic import is_disk_full, mentions_no_space, no_space_error

__all__ = ["GdalErrors", "gdal_errors", "verify_raster"]

RASTERIO_LOGGERS = ("rasterio._env", "rasterio._err")
_FAILURE_MESSAGE = "GDAL signalled an error"
_CPLE_OPEN_FAILED = 4


class GdalErrors:
    """The GDAL failures seen during one :func:`gdal_errors` block (of its thread)."""

    def __init__(self, name, folder):
        self.name = os.fspath(name)
        self.folder = folder
        self.failures: list[tuple[int, str]] = []  # (CPLE number, message)
        self.tiff: list[str] = []  # libtiff modules that reported an error

    def __bool__(self) -> bool:
        return bool(self.failures or self.tiff)

    def messages(self) -> list[str]:
        return [msg for _, msg in self.failures] + [f"libtiff {m} failed" for m in self.tiff]

    def error(self, exc: BaseException | None = None) -> OutputError:
        """The one-line error for these failures (or for ``exc``)."""
        if is_disk_full(exc, self.folder) or any(map(mentions_no_space, self.messages())):
            return no_space_error(self.name)
        reasons = self.messages()
        if exc is not None:
            reasons.insert(0, str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        first = " ".join(reasons[0].split())[:200] if reasons else "unknown failure"
        more = f" (and {len(reasons) - 1} more GDAL errors)" if len(reasons) > 1 else ""
        return OutputError(f"cannot write {self.name}: {first}{more}")

    def check(self) -> None:
        """Raise the error of the failures recorded so far, if any."""
        if self:
            raise self.error()


class _Collector(logging.Handler):
    def __init__(self, errors: GdalErrors, thread: int):
        super().__init__(logging.DEBUG)
        self.errors = errors
        self.thread = thread

    def emit(self, record: logging.LogRecord) -> None:
        if record.thread != self.thread:
            return
        if record.levelno >= logging.CRITICAL:
            self.errors.failures.append((0, record.getMessage()))
            return
        if not str(record.msg).startswith(_FAILURE_MESSAGE):
            return
        args = record.args if isinstance(record.args, tuple) else ()
        err_no = args[0] if len(args) == 2 and isinstance(args[0], int) else 0
        msg = str(args[1]) if len(args) == 2 else record.getMessage()
        if err_no == _CPLE_OPEN_FAILED and "No such file or directory" in msg:
            return  # rasterio probing for a file to replace: not a failure of the write
        self.errors.failures.append((err_no, msg))


# -- the loggers' levels (INFO is needed to see the failures), shared by every active block --

_lock = threading.Lock()
_active = 0
_saved_levels: dict[str, int] = {}


def _listen() -> None:
    global _active
    with _lock:
        if _active == 0:
            for name in RASTERIO_LOGGERS:
                logger = logging.getLogger(name)
                _saved_levels[name] = logger.level
                if logger.getEffectiveLevel() > logging.INFO:
                    logger.setLevel(logging.INFO)
        _active += 1


def _stop_listening() -> None:
    global _active
    with _lock:
        _active -= 1
        if _active == 0:
            for name, level in _saved_levels.items():
                logging.getLogger(name).setLevel(level)
            _saved_levels.clear()


# -- libtiff's process-wide error handler --

_TIFF_HANDLER = ctypes.CFUNCTYPE(None, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p)
_tiff_state: dict = {"lib": None, "tried": False, "old": None, "users": 0}
_tiff_collectors: dict[int, list[GdalErrors]] = {}


@_TIFF_HANDLER
def _tiff_error(module, fmt, args):  # pragma: no cover - called from C
    with contextlib.suppress(Exception):
        name = module.decode("utf-8", "replace") if module else "?"
        for errors in _tiff_collectors.get(threading.get_ident(), ()):
            errors.tiff.append(name)


def _tiff_library():
    """rasterio's libtiff (its TIFFSetErrorHandler), or None."""
    if not _tiff_state["tried"]:
        _tiff_state["tried"] = True
        try:
            import rasterio._io

            fn = ctypes.CDLL(rasterio._io.__file__).TIFFSetErrorHandler
            fn.restype = ctypes.c_void_p
            fn.argtypes = [ctypes.c_void_p]
            _tiff_state["lib"] = fn
        except (ImportError, OSError, AttributeError):
            _tiff_state["lib"] = None
    return _tiff_state["lib"]


def _tiff_listen(errors: GdalErrors) -> None:
    with _lock:
        _tiff_collectors.setdefault(threading.get_ident(), []).append(errors)
        fn = _tiff_library()
        if fn is not None and _tiff_state["users"] == 0:
            _tiff_state["old"] = fn(ctypes.cast(_tiff_error, ctypes.c_void_p))
        _tiff_state["users"] += 1


def _tiff_stop(errors: GdalErrors) -> None:
    with _lock:
        mine = _tiff_collectors.get(threading.get_ident(), [])
        if errors in mine:
            mine.remove(errors)
        if not mine:
            _tiff_collectors.pop(threading.get_ident(), None)
        _tiff_state["users"] -= 1
        fn = _tiff_state["lib"]
        if fn is not None and _tiff_state["users"] == 0:
            fn(_tiff_state["old"])


@contextlib.contextmanager
def gdal_errors(name, *, folder=None) -> Iterator[GdalErrors]:
    """Collect the GDAL failures of this thread while writing ``name``; raise at the end.

    Wrap the writes *and the close* of the dataset. At the end of the block:

    * if the body raised an exception and the disk of ``folder`` (default: ``name``'s) is full
      (:func:`tinbuild.io.write.atomic.is_disk_full`), ``OutputError("no space left on device
      writing NAME")`` replaces it; other exceptions pass unchanged;
    * if the body ended normally but GDAL (or libtiff) reported a failure, the block raises
      :class:`OutputError`: the no-space message when the disk is full (or a message says
      so), else ``cannot write NAME: <GDAL's first message>``.

    Yields the :class:`GdalErrors` being collected (``errors.check()`` raises early).
    """
    name = os.fspath(name)
    folder = folder if folder is not None else os.path.dirname(os.path.abspath(name))
    errors = GdalErrors(name, folder)
    collector = _Collector(errors, threading.get_ident())
    loggers = [logging.getLogger(n) for n in RASTERIO_LOGGERS]
    _listen()
    _tiff_listen(errors)
    for logger in loggers:
        logger.addHandler(collector)
    try:
        yield errors
    except Exception as exc:
        if is_disk_full(exc, folder):
            raise no_space_error(name) from exc
        raise
    finally:
        for logger in loggers:
            logger.removeHandler(collector)
        _tiff_stop(errors)
        _stop_listening()
    errors.check()


def _block_windows(width: int, height: int, block: tuple[int, int]):
    """The first and the last block of a band, as rasterio windows."""
    from rasterio.windows import Window

    bh, bw = max(1, block[0]), max(1, block[1])
    last_row, last_col = ((height - 1) // bh) * bh, ((width - 1) // bw) * bw
    first = Window(0, 0, min(bw, width), min(bh, height))
    last = Window(last_col, last_row, width - last_col, height - last_row)
    return first, last


def _read_ends(ds) -> None:
    for band in range(1, ds.count + 1):
        for window in _block_windows(ds.width, ds.height, ds.block_shapes[band - 1]):
            ds.read(band, window=window)


def _tiff_blocks_missing(ds, file_size: int, sparse_ok: bool) -> str | None:
    """What is wrong with the blocks of a GeoTIFF (None: nothing).

    A block GDAL could not write has no size in the TIFF directory (or, when the directory
    itself could not be rewritten, every block has none); GDAL reads such a block as empty,
    without an error, so reading alone proves nothing. GDAL's ``TIFF`` metadata domain gives
    each block's offset and size (BLOCK_OFFSET_x_y, BLOCK_SIZE_x_y).
    """
    for band in range(1, ds.count + 1):
        bh, bw = ds.block_shapes[band - 1]
        nx, ny = -(-ds.width // bw), -(-ds.height // bh)
        if ds.get_tag_item("BLOCK_OFFSET_0_0", "TIFF", bidx=band) is None:
            return None  # not a TIFF, or GDAL does not tell: the reads must do
        for j in range(ny):
            for i in range(nx):
                offset = int(ds.get_tag_item(f"BLOCK_OFFSET_{i}_{j}", "TIFF", bidx=band) or 0)
                size = int(ds.get_tag_item(f"BLOCK_SIZE_{i}_{j}", "TIFF", bidx=band) or 0)
                if size == 0 and not sparse_ok:
                    return f"block {i},{j} of band {band} was never written"
                if offset + size > file_size:
                    return f"block {i},{j} of band {band} lies past the end of the file"
    return None


def _is_tiff(path) -> bool:
    """The file starts as a TIFF or a BigTIFF does (either byte order)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError:
        return False
    return head in (b"II*\0", b"MM\0*", b"II+\0", b"MM\0+")


def verify_raster(
    path, width: int, height: int, count: int, *, name=None, sparse_ok: bool = False
) -> None:
    """Prove that the raster at ``path`` is complete: reopen it, check its size, read the
    first and the last block of every band and of every overview level, and for a GeoTIFF
    check that every block was written and lies inside the file.

    ``width``, ``height``, ``count``: what was written. ``name``: the output named in the error
    (default ``path``). ``sparse_ok``: the GeoTIFF was made with ``SPARSE_OK=TRUE`` (empty
    blocks are then left out on purpose). Raises :class:`OutputError` -- ``no space left on
    device writing NAME`` when the disk is full, else ``cannot write NAME: it came out ...``.
    """
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioError

    shown = os.fspath(name if name is not None else path)
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    file_size = os.path.getsize(path)
    problem = None
    # a TIFF is opened without its georeferencing, which nothing here checks: its CRS built
    # from the GeoKeys is a search of PROJ's database (15-20 ms of a small DEM)
    bare = {"GEOREF_SOURCES": "NONE"} if _is_tiff(path) else {}
    try:
        with gdal_errors(shown, folder=folder), warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)  # that of the bare open
            with rasterio.open(path, **bare) as ds:
                if (ds.width, ds.height, ds.count) != (width, height, count):
                    got = f"{ds.width} x {ds.height} x {ds.count}"
                    raise OutputError(
                        f"cannot write {shown}: it came out {got} instead of "
                        f"{width} x {height} x {count}"
                    )
                problem = _tiff_blocks_missing(ds, file_size, sparse_ok)
                _read_ends(ds)
                levels = len(ds.overviews(1)) if count else 0
            for level in range(levels):
                if problem:
                    break
                with rasterio.open(path, overview_level=level, **bare) as ov:
                    problem = _tiff_blocks_missing(ov, file_size, sparse_ok)
                    _read_ends(ov)
    except RasterioError as exc:
        if is_disk_full(exc, folder):
            raise no_space_error(shown) from None
        reason = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise OutputError(f"cannot write {shown}: it came out incomplete ({reason})") from None
    if problem:
        if is_disk_full(None, folder):
            raise no_space_error(shown)
        raise OutputError(f"cannot write {shown}: it came out incomplete ({problem})")
