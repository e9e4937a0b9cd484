"""Atomic output: temporary files in the target folder, renamed into place at the end.

A writer never writes the user's file directly. :func:`atomic_output` hands it temporary
paths in the *same* folder as the output (so that the final rename stays on one file system,
atomic per file), and only when the writer returns without an exception are the temporary
files renamed to their final names. On any exception -- including ``KeyboardInterrupt`` --
every temporary file is deleted and an existing output is left exactly as it was.

The promises hold at the moment of the rename, not only at the check before the work:

* **No clobbering.** Without ``overwrite`` the rename refuses a target that appeared while the
  writer was working (another run writing the same output): ``renameat2(RENAME_NOREPLACE)``
  where the kernel and file system have it, else a hard link and unlink, which fail the same
  way. Only on a file system with neither does a check right before a plain rename remain.
* **Only regular files are replaced** (or symlinks to one): a device, FIFO, socket or folder
  is refused, ``overwrite`` or not (:func:`check_replaceable`).
* **All or none.** A multi-file dataset (a shapefile: ``.shp .shx .dbf .prj .cpg``) is renamed
  sidecars first and main file last, so that a reader that opens the main file sees it only
  once the rest is in place. An old file that is replaced is first hard-linked (or, where
  links are not possible, renamed) to a backup name, so that if a later rename fails every
  file already renamed is put back. Inside :func:`commit_group`, the renames of *every*
  output of the group wait for the group's end and are done in one short step
  (:meth:`CommitGroup.commit`), during which SIGINT, SIGTERM and SIGHUP are held back.
* When an old dataset is replaced, its sidecars that the new dataset does not have (an old
  ``.prj``, a ``.qix`` spatial index, ...) are removed only after every new file is in place.
* A writer that fails because the disk (or quota) is full gets the one-line error
  ``no space left on device writing NAME``, whatever the library said.

Temporary names are ``.<stem>.tinbuild-tmp-<12 hex digits><ext>`` (the stem reduced to
letters, digits and ``._-+``, so that GDAL opens exactly the name we give it), and every file a
library makes next to them (SQLite's ``-journal``, GDAL's ``.aux.xml``) carries the same token.
A process killed by SIGKILL cannot remove them; :func:`remove_stale_temporaries`, called by
every :func:`atomic_output` for its folder, removes those of ours older than a day.
"""

from __future__ import annotations

import contextlib
import contextvars
import ctypes
import errno
import os
import re
import signal
import stat
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

from tinbuild.errors import OutputError, TinbuildError

__all__ = [
    "STALE_AGE_S",
    "AtomicTarget",
    "CommitGroup",
    "atomic_output",
    "check_output_path",
    "check_replaceable",
    "commit_group",
    "deferred_signals",
    "is_disk_full",
    "mentions_no_space",
    "no_space_error",
    "remove_stale_temporaries",
]

# Files that belong to an existing shapefile-like dataset without being written by us; they go
# when the dataset is replaced (a stale spatial index would describe the old geometry).
STALE_SIDECARS = (".qix", ".sbn", ".sbx", ".qpj", ".fix", ".shp.xml")

TMP_TOKEN = ".tinbuild-tmp-"
"""The part of every temporary name that marks it as ours."""

STALE_AGE_S = 86400.0
"""Temporaries of ours older than this (seconds) are left-overs of a killed run."""

_TOKEN_HEX = 12
# ".<stem>.tinbuild-tmp-<token><tail>": the tail is the extension we gave (".gpkg", ".shx",
# ".tif.aux.xml", ".old.shp") and what a library appends to it ("-journal", "-wal", ".aux.xml").
_TMP_NAME = re.compile(
    rf"\.(?P<stem>.*){re.escape(TMP_TOKEN)}(?P<token>[0-9a-f]{{{_TOKEN_HEX}}})"
    r"(?P<tail>(?:[.-][A-Za-z0-9_.+-]*)?)",
    re.DOTALL,
)
_SAFE_CHARS = re.compile(r"[^A-Za-z0-9._+-]")
_STEM_MAX = 64  # the temporary name stays far below NAME_MAX (255 bytes)


def _safe(text: str, limit: int) -> str:
    return _SAFE_CHARS.sub("_", text)[:limit]


class AtomicTarget:
    """The temporary paths of one output, handed to the writer by :func:`atomic_output`.

    ``tmp`` is the temporary main file; :meth:`sidecar` gives the temporary path of a sidecar
    (same temporary stem, another extension), ``final`` the user's path.
    """

    def __init__(self, final: Path, token: str, sidecars: tuple[str, ...]):
        self.final = final
        self.token = token
        self.sidecars = sidecars
        # The real extension stays last so that GDAL picks the driver from the temporary name;
        # the stem is reduced to plain characters (GDAL drops a newline from a path, and would
        # then write another file than the one we look for).
        self._tmp_stem = f".{_safe(final.stem, _STEM_MAX)}{TMP_TOKEN}{token}"
        self.tmp = final.with_name(self._tmp_stem + _safe(final.suffix, 16))

    def sidecar(self, ext: str) -> Path:
        """Temporary path of the sidecar with extension ``ext`` (for example ``".dbf"``)."""
        return self.final.with_name(self._tmp_stem + ext)

    def final_sidecar(self, ext: str) -> Path:
        """Final path of the sidecar with extension ``ext``."""
        return self.final.with_name(self.final.stem + ext)

    def _backup(self, ext: str) -> Path:
        """Where the old file of ``ext`` (``""``: the main file) waits during the commit."""
        return self.final.with_name(f"{self._tmp_stem}.old{_safe(ext or self.final.suffix, 16)}")

    def temporary_files(self) -> list[Path]:
        """Every file in the target folder that carries this output's temporary token."""
        folder = self.final.parent
        try:
            names = os.listdir(folder)
        except OSError:
            return []
        return [folder / name for name in names if name.startswith(self._tmp_stem)]


# --------------------------------------------------------------------------------------------
# checks


_KINDS = (
    (stat.S_ISCHR, "character device"),
    (stat.S_ISBLK, "block device"),
    (stat.S_ISFIFO, "FIFO (named pipe)"),
    (stat.S_ISSOCK, "socket"),
)


def check_replaceable(path: str | os.PathLike) -> None:
    """Refuse an output path that is neither absent nor a regular file (or a symlink to one).

    A device node, FIFO, socket or folder is never replaced, ``--overwrite`` or not. A dangling
    symlink is accepted (replacing it loses nothing). Raises :class:`OutputError`.
    """
    p = os.fspath(path)
    try:
        mode = os.stat(p).st_mode  # follows a symlink: what it points to counts
    except FileNotFoundError:
        return
    except OSError as exc:
        raise OutputError(f"cannot write {p}: {exc.strerror or type(exc).__name__}") from None
    if stat.S_ISREG(mode):
        return
    if stat.S_ISDIR(mode):
        raise OutputError(f"{p} is a folder, not an output file")
    kind = next((name for test, name in _KINDS if test(mode)), "special file")
    raise OutputError(
        f"cannot write {p}: it is a {kind}, not a regular file (tinbuild replaces only "
        "regular files, --overwrite or not)"
    )


def _exists_error(path) -> OutputError:
    return OutputError(f"{path} exists; use --overwrite to replace it")


def check_output_path(path: str | os.PathLike, *, overwrite: bool = False, sidecars=()) -> Path:
    """Check that ``path`` may be written: folder exists and is writable, no clobbering, and
    nothing but regular files in the way (:func:`check_replaceable`).

    Returns the path as an absolute :class:`~pathlib.Path`; raises :class:`OutputError`.
    """
    final = Path(os.path.abspath(os.fspath(path)))
    folder = final.parent
    if final.is_dir():
        raise OutputError(f"{final} is a folder, not an output file")
    if not folder.is_dir():
        raise OutputError(f"cannot write {final}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {final}: folder {folder} is not writable")
    candidates = [final] + [final.with_name(final.stem + ext) for ext in sidecars]
    for candidate in candidates:
        check_replaceable(candidate)
    if not overwrite:
        for candidate in candidates:
            if os.path.lexists(candidate):
                raise _exists_error(candidate)
    return final


# --------------------------------------------------------------------------------------------
# disk full


_NO_SPACE_WORDS = re.compile(
    r"no space left|disk is full|disk full|quota exceeded|requested and \d+ written", re.I
)
_FULL_BYTES = 1 << 20  # a write failed and less than this is free: the disk is full


def _free_bytes(folder) -> int | None:
    try:
        st = os.statvfs(folder)
    except (OSError, AttributeError):
        return None
    # root may use the blocks reserved for it; others stop at the available ones
    blocks = st.f_bfree if hasattr(os, "geteuid") and os.geteuid() == 0 else st.f_bavail
    return blocks * st.f_frsize


def mentions_no_space(text: str) -> bool:
    """Whether an error message says that the disk (or quota) is full."""
    return _NO_SPACE_WORDS.search(text) is not None


def is_disk_full(exc: BaseException | None, folder) -> bool:
    """Whether a write into ``folder`` that failed with ``exc`` (None: a failure reported
    otherwise, e.g. by GDAL's error handler) failed because the disk or quota is full.

    Yes when the error (or one it was raised from) is ENOSPC / EDQUOT or says so in words
    (SQLite's "database or disk is full", numpy's "N requested and M written", ...), or when
    less than 1 MiB is left on the folder's file system.
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1)):
            return True
        if mentions_no_space(str(exc)):
            return True
        exc = exc.__cause__ or exc.__context__
    free = _free_bytes(folder)
    return free is not None and free < _FULL_BYTES


def no_space_error(name) -> OutputError:
    """The one-line error of a write that ran out of disk space."""
    return OutputError(f"no space left on device writing {os.fspath(name)}")


# Exceptions of a writer that are failures of the write itself (not of the data): these become
# "no space left on device writing NAME" when the disk is full.
_IO_ERROR_MODULES = ("pyogrio", "rasterio", "fiona", "sqlite3", "numpy", "osgeo")


def _is_write_failure(exc: BaseException) -> bool:
    if isinstance(exc, OSError):
        return True
    if isinstance(exc, OutputError):
        return True  # "internal error: no table ..." of a half-made GeoPackage, and the like
    if isinstance(exc, TinbuildError):
        return False  # bad data or options: the disk has nothing to do with it
    module = type(exc).__module__.split(".")[0]
    return isinstance(exc, Exception) and module in _IO_ERROR_MODULES


# --------------------------------------------------------------------------------------------
# stale temporaries


def remove_stale_temporaries(folder, max_age_s: float = STALE_AGE_S) -> list[Path]:
    """Remove our temporaries in ``folder`` left by a killed run; returns what was removed.

    Only regular files whose name is exactly one of ours
    (``.<stem>.tinbuild-tmp-<12 hex digits><ext>``, with a library's ``-journal`` and the
    like) and whose every file of the same token was last modified more than ``max_age_s``
    seconds ago are removed; a folder, a symlink, another program's file or the temporary of a
    run still at work (its files are recent) is never touched. Errors are ignored.
    """
    folder = os.fspath(folder)
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return []
    now = time.time()
    by_token: dict[str, list[tuple[str, bool]]] = {}
    for entry in entries:
        m = _TMP_NAME.fullmatch(entry.name)
        if m is None:
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        old = stat.S_ISREG(st.st_mode) and now - st.st_mtime > max_age_s
        if stat.S_ISREG(st.st_mode) and hasattr(os, "getuid") and st.st_uid != os.getuid():
            old = False  # another user's run: not ours to judge
        by_token.setdefault(m["token"], []).append((entry.path, old))
    removed = []
    for files in by_token.values():
        if not all(old for _, old in files):
            continue
        for path, _ in files:
            with contextlib.suppress(OSError):
                os.unlink(path)
                removed.append(Path(path))
    return removed


# --------------------------------------------------------------------------------------------
# renames


_AT_FDCWD = -100
_RENAME_NOREPLACE = 1
_renameat2_fn = None
_renameat2_state = "unknown"  # "unknown", "ok", "missing"


def _renameat2():
    """libc's renameat2, or None (not Linux, an old libc)."""
    global _renameat2_fn, _renameat2_state
    if _renameat2_state == "unknown":
        _renameat2_state = "missing"
        if sys.platform.startswith("linux"):
            try:
                fn = ctypes.CDLL(None, use_errno=True).renameat2
            except (OSError, AttributeError):
                fn = None
            if fn is not None:
                fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                               ctypes.c_uint]  # fmt: skip
                fn.restype = ctypes.c_int
                _renameat2_fn, _renameat2_state = fn, "ok"
    return _renameat2_fn


# errors that mean "this file system cannot do that", not "it failed"
_UNSUPPORTED = {errno.EINVAL, errno.ENOSYS, errno.EPERM, errno.EMLINK, errno.EXDEV,
                getattr(errno, "ENOTSUP", -1), getattr(errno, "EOPNOTSUPP", -1)}  # fmt: skip


def _rename_noreplace(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst``, failing with :class:`FileExistsError` if ``dst`` exists --
    at the moment of the rename, also when another process made it a moment ago."""
    fn = _renameat2()
    if fn is not None:
        if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), _RENAME_NOREPLACE) == 0:
            return
        err = ctypes.get_errno()
        if err == errno.EEXIST:
            raise FileExistsError(err, os.strerror(err), os.fspath(dst))
        if err not in _UNSUPPORTED:
            raise OSError(err, os.strerror(err), os.fspath(src), None, os.fspath(dst))
    try:
        os.link(src, dst, follow_symlinks=False)
    except FileExistsError:
        raise
    except OSError as exc:
        if exc.errno not in _UNSUPPORTED:
            raise
        # a file system without hard links: the check comes as close to the rename as it can
        if os.path.lexists(dst):
            raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), os.fspath(dst)) from None
        os.rename(src, dst)
        return
    os.unlink(src)


def _set_aside(final: Path, backup: Path) -> bool:
    """Keep the old ``final`` under ``backup`` during the commit. A hard link keeps ``final``
    in place until the new file replaces it (True); where links are not possible it is
    renamed (False: ``final`` is absent until the new file is renamed in)."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(backup)
    try:
        os.link(final, backup, follow_symlinks=False)
        return True
    except OSError as exc:
        if exc.errno not in _UNSUPPORTED:
            raise
    os.rename(final, backup)
    return False


#: attempts at setting an old file aside while other runs keep replacing it (_place)
_SET_ASIDE_TRIES = 100


def _place(p: _Pending, tmp: Path, final: Path, backup: Path) -> bool | None:
    """Rename ``tmp`` to ``final`` if nothing is there (None); else, with ``overwrite``, set
    the old file aside under ``backup`` (True: linked, False: renamed; the caller replaces it).
    Another run may replace or remove ``final`` between our look and our link: the link then
    fails with "no such file" (Linux refuses to link an inode whose last name just went), and
    we look again."""
    for _ in range(_SET_ASIDE_TRIES):
        try:
            _rename_noreplace(tmp, final)
            return None
        except FileExistsError:
            if not p.overwrite:
                raise _exists_error(final) from None
        check_replaceable(final)
        try:
            return _set_aside(final, backup)
        except FileNotFoundError:
            continue
    raise OSError(errno.EBUSY, "other runs kept replacing it", os.fspath(final))


def _remove_quietly(paths: Iterable[Path]) -> None:
    for p in paths:
        with contextlib.suppress(FileNotFoundError, IsADirectoryError, PermissionError):
            os.unlink(p)


class _Pending:
    """One output whose writer has finished: what its commit renames and removes."""

    def __init__(self, target: AtomicTarget, overwrite: bool, stale: tuple[str, ...]):
        self.target = target
        self.overwrite = overwrite
        t = target
        self.produced = [ext for ext in t.sidecars if os.path.exists(t.sidecar(ext))]
        if not os.path.exists(t.tmp):
            raise OutputError(f"internal error: the writer produced no {t.final.name}")
        # sidecars first, the main file last
        self.moves = [(ext, t.sidecar(ext), t.final_sidecar(ext)) for ext in self.produced]
        self.moves.append(("", t.tmp, t.final))
        missing = [ext for ext in t.sidecars if ext not in self.produced]
        self.leftovers = [t.final_sidecar(ext) for ext in missing + list(stale)]

    def check(self) -> None:
        for _, tmp, final in self.moves:
            if not os.path.exists(tmp):
                raise OutputError(f"cannot write {final}: its temporary file {tmp.name} is gone")
            check_replaceable(final)
            if not self.overwrite and os.path.lexists(final):
                raise _exists_error(final)

    def discard(self, keep: Iterable[Path] = ()) -> None:
        keep = set(keep)
        _remove_quietly(f for f in self.target.temporary_files() if f not in keep)


def _undo(done: list[tuple[Path, Path | None]]) -> list[tuple[Path, Path | None]]:
    """Put back what the renames in ``done`` changed, newest first; returns what could not be
    put back."""
    failed = []
    for final, backup in reversed(done):
        try:
            if backup is None:
                os.unlink(final)  # it did not exist before: ours, placed without replacing
            else:
                os.replace(backup, final)
        except OSError:
            failed.append((final, backup))
    return failed


def _commit(pending: list[_Pending]) -> list[Path]:
    """Rename every pending output into place, all or none; returns the final main paths."""
    done: list[tuple[Path, Path | None]] = []
    backups: list[Path] = []
    current = None
    try:
        for p in pending:  # every refusal before the first rename
            p.check()
        for p in pending:
            for ext, tmp, final in p.moves:
                current = final
                backup = p.target._backup(ext)
                linked = _place(p, tmp, final, backup)
                if linked is None:
                    done.append((final, None))
                    continue
                backups.append(backup)
                if not linked:
                    done.append((final, backup))  # restoring the backup undoes the rename
                os.replace(tmp, final)
                if linked:
                    done.append((final, backup))
    except BaseException as exc:
        lost = _undo(done)
        # a backup whose restore failed is the only copy of the old file: it stays
        kept = {backup for _, backup in lost if backup is not None}
        for p in pending:
            p.discard(keep=kept)
        if isinstance(exc, OSError):
            reason = exc.strerror or str(exc)
            tail = ""
            if lost:
                tail = " (could not put back " + ", ".join(str(f) for f, _ in lost) + ")"
            raise OutputError(f"cannot write {current}: {reason}{tail}") from exc
        raise
    _remove_quietly(backups)
    # Only now, with every new dataset complete, do the old datasets' leftovers go.
    for p in pending:
        _remove_quietly(p.leftovers)
        p.discard()
    return [p.target.final for p in pending]


# --------------------------------------------------------------------------------------------
# signals and commit groups

_DEFERRED = tuple(
    s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None
)


@contextlib.contextmanager
def deferred_signals(signals: Iterable[int] = _DEFERRED) -> Iterator[list[int]]:
    """Hold back SIGINT, SIGTERM and SIGHUP for the duration of a short step.

    In the main thread the signals' handlers are replaced by one that only records them; at
    the end the old handlers are put back and every recorded signal is raised again, so that
    the program reacts to it (a KeyboardInterrupt, the CLI's interrupt guard, or the default
    action) only after the step. A signal that was ignored stays ignored. Elsewhere than in the
    main thread (where Python runs no signal handler) this does nothing. Yields the list of
    signals received so far.
    """
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    old = {}

    def record(signum, frame):
        received.append(signum)

    try:
        for sig in signals:
            handler = signal.getsignal(sig)
            if handler is signal.SIG_IGN or handler is None:
                continue
            old[sig] = handler
            signal.signal(sig, record)
        yield received
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        for sig in dict.fromkeys(received):
            signal.raise_signal(sig)


_GROUP: contextvars.ContextVar[CommitGroup | None] = contextvars.ContextVar(
    "tinbuild_commit_group", default=None
)


class CommitGroup:
    """The outputs of one run, renamed into place together (see :func:`commit_group`).

    ``pending`` lists the final paths of the outputs whose writers have finished and that wait
    for the commit; ``committed`` those already renamed into place (main files, in order).
    """

    def __init__(self):
        self._pending: list[_Pending] = []
        self.committed: list[Path] = []

    @property
    def pending(self) -> list[Path]:
        return [p.target.final for p in self._pending]

    def _add(self, item: _Pending) -> None:
        self._pending.append(item)

    def commit(self, *, defer_signals: bool = True) -> list[Path]:
        """Rename every pending output into place, all or none, as one short step.

        Every refusal (an output that appeared meanwhile without ``overwrite``, a device in the
        way) is found before the first rename; if a rename fails, those already done are undone
        (old files restored from their backups). SIGINT / SIGTERM / SIGHUP are held back during
        the step (:func:`deferred_signals`) unless ``defer_signals`` is False. On failure every
        temporary file is removed and :class:`OutputError` is raised. Returns the final paths
        committed by this call (also appended to :attr:`committed`). Calling it again commits
        only the outputs added since.
        """
        pending, self._pending = self._pending, []
        if not pending:
            return []
        step = deferred_signals() if defer_signals else contextlib.nullcontext()
        with step:  # a held-back signal is raised again at its end: record the commit first
            done = _commit(pending)
            self.committed.extend(done)
        return done

    def discard(self) -> None:
        """Remove the temporary files of every pending output; nothing is renamed."""
        pending, self._pending = self._pending, []
        for p in pending:
            p.discard()


@contextlib.contextmanager
def commit_group() -> Iterator[CommitGroup]:
    """Commit the outputs of every :func:`atomic_output` inside the block as one step.

    Inside the block each writer writes its temporary files as usual, but the renames wait for
    the block's end; then :meth:`CommitGroup.commit` renames all of them (all or none). On an
    exception inside the block every temporary file is removed and nothing is renamed. The
    group belongs to the current thread (and asyncio task): another thread's writers are not
    in it. A program that wants to hold signals itself, or to report in between, can call
    ``group.commit()`` inside the block; whatever is added after that is committed at the end.

    Examples
    --------
    >>> with commit_group() as group:  # doctest: +SKIP
    ...     write_tin("tin.gpkg", tin)
    ...     write_dem("dem.tif", tin, grid)
    >>> group.committed  # doctest: +SKIP
    [PosixPath('/data/tin.gpkg'), PosixPath('/data/dem.tif')]
    """
    group = CommitGroup()
    token = _GROUP.set(group)
    try:
        yield group
    except BaseException:
        _GROUP.reset(token)
        group.discard()
        raise
    _GROUP.reset(token)
    group.commit()


# --------------------------------------------------------------------------------------------


@contextlib.contextmanager
def atomic_output(
    path: str | os.PathLike,
    *,
    overwrite: bool = False,
    sidecars: Iterable[str] = (),
    stale_sidecars: Iterable[str] = (),
) -> Iterator[AtomicTarget]:
    """Context manager for writing ``path`` (and its ``sidecars``) atomically.

    Parameters
    ----------
    path
        The user's output file.
    overwrite
        Replace an existing output; without it an existing output (or one of its sidecars) is
        an :class:`OutputError`, also when it appears while the writer works.
    sidecars
        Extensions (with the dot) of the files that belong to the dataset, e.g.
        ``(".shx", ".dbf", ".prj", ".cpg")`` for a shapefile. The writer may leave some of them
        out (a ``.prj`` without a CRS); those of an old dataset are then removed.
    stale_sidecars
        Further extensions that an old dataset may have and that are removed when it is
        replaced (spatial indexes and the like; :data:`STALE_SIDECARS` for a shapefile).

    Yields
    ------
    AtomicTarget
        ``target.tmp`` is the temporary main file, ``target.sidecar(ext)`` a temporary
        sidecar; all are in the output's folder.

    Inside :func:`commit_group` the renames wait for the group's commit; elsewhere they happen
    when the block ends. A write that fails with the disk full raises
    ``OutputError("no space left on device writing NAME")``.

    Examples
    --------
    >>> with atomic_output("tin.gpkg", overwrite=True) as target:  # doctest: +SKIP
    ...     write_something(target.tmp)
    """
    sidecars = tuple(sidecars)
    stale = tuple(e for e in stale_sidecars if e not in sidecars)
    final = check_output_path(path, overwrite=overwrite, sidecars=sidecars)
    remove_stale_temporaries(final.parent)
    # (os.urandom is what secrets.token_hex uses; importing secrets costs hashlib and hmac)
    target = AtomicTarget(final, os.urandom(_TOKEN_HEX // 2).hex(), sidecars)
    try:
        yield target
    except BaseException as exc:
        full = isinstance(exc, Exception) and _is_write_failure(exc)
        full = full and is_disk_full(exc, final.parent)  # before the temporaries go
        _remove_quietly(target.temporary_files())
        if full:
            raise no_space_error(final) from exc
        if isinstance(exc, OSError):
            reason = exc.strerror or str(exc)
            raise OutputError(f"cannot write {final}: {reason}") from exc
        raise
    try:
        item = _Pending(target, overwrite, stale)
    except BaseException:
        _remove_quietly(target.temporary_files())
        raise
    group = _GROUP.get()
    if group is not None:
        group._add(item)
        return
    _commit([item])
