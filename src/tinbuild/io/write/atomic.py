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

Temporary names are ``.<stem>.tinbuild-tmp-<host>-<pid>-<12 hex digits><ext>`` (the stem
reduced to letters, digits and ``._-+``, so that GDAL opens exactly the name we give it; the
host and the process that writes them), and every file a library makes next to them (SQLite's
``-journal``, GDAL's ``.aux.xml``) carries the same token.

A process killed by SIGKILL cannot clean up. What it leaves is put right by the next run that
writes to the same folder (:func:`recover_folder`, called for every output folder before the
outputs are checked, and by every :func:`atomic_output`):

* its temporaries are removed once their process is gone (this host: the pid no longer runs,
  or runs a newer process; another host, or a name without host and pid: a day after they were
  last written) -- :func:`remove_stale_temporaries`;
* a commit it was in the middle of is undone: before its first rename a commit of more than
  one file writes a small journal (``.tinbuild-commit-<host>-<pid>-<token>.json``, in the
  folder of the first output; a pointer to it in each other folder) naming every rename, the
  identity (device, inode, size, time) of each new file and where each old file waits; the next
  run finds the journal, removes the new files it names -- only those whose identity still
  matches, never another file -- and puts the old ones back. A shapefile set half renamed, a DEM
  without its ``.qml``, a TIN without its contours sibling: the folder is as before the killed
  commit, and a rerun (``--skip-existing``) writes the outputs whole.

The renames of a commit and the cleaning up of a run whose thread is abandoned
(:func:`abandon`: the command's main thread, on a signal the run did not reach a check point
for) exclude each other (:class:`Scope`).
"""

from __future__ import annotations

import contextlib
import contextvars
import ctypes
import errno
import json
import os
import re
import shutil
import signal
import stat
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

from tinbuild.errors import Cancelled, OutputError, TinbuildError

__all__ = [
    "STALE_AGE_S",
    "AtomicTarget",
    "CommitGroup",
    "Scope",
    "abandon",
    "atomic_output",
    "check_output_path",
    "check_replaceable",
    "commit_group",
    "deferred_signals",
    "is_disk_full",
    "mentions_no_space",
    "no_space_error",
    "recover_folder",
    "remove_stale_temporaries",
    "seal_process",
    "create_file",
    "scoped",
]

# Files that belong to an existing shapefile-like dataset without being written by us; they go
# when the dataset is replaced (a stale spatial index would describe the old geometry).
STALE_SIDECARS = (".qix", ".sbn", ".sbx", ".qpj", ".fix", ".shp.xml")

TMP_TOKEN = ".tinbuild-tmp-"
"""The part of every temporary name that marks it as ours."""

STALE_AGE_S = 86400.0
"""Temporaries of ours that another host (or an older tinbuild, without host and pid in their
names) left are left-overs of a killed run once they are this old (seconds)."""

_TOKEN_HEX = 12
# ".<stem>.tinbuild-tmp-<host>-<pid>-<token><tail>" (older runs: without "<host>-<pid>-"): the
# tail is the extension we gave (".gpkg", ".shx", ".tif.aux.xml", ".old.shp") and what a
# library appends to it ("-journal", "-wal", ".aux.xml").
_TMP_NAME = re.compile(
    rf"\.(?P<stem>.*){re.escape(TMP_TOKEN)}(?:(?P<host>[A-Za-z0-9_]+)-(?P<pid>[0-9]+)-)?"
    rf"(?P<token>[0-9a-f]{{{_TOKEN_HEX}}})(?P<tail>(?:[.-][A-Za-z0-9_.+-]*)?)",
    re.DOTALL,
)
# A commit's journal (.json, in the folder of its first output) and pointers to it (.pointer,
# in its other folders).
_JOURNAL_PREFIX = ".tinbuild-commit-"
_JOURNAL_NAME = re.compile(
    re.escape(_JOURNAL_PREFIX)
    + rf"(?P<host>[A-Za-z0-9_]+)-(?P<pid>[0-9]+)-(?P<token>[0-9a-f]{{{_TOKEN_HEX}}})"
    r"\.(?P<kind>json|pointer)"
)
_SAFE_CHARS = re.compile(r"[^A-Za-z0-9._+-]")
_STEM_MAX = 64  # the temporary name stays far below NAME_MAX (255 bytes)


def _safe(text: str, limit: int) -> str:
    return _SAFE_CHARS.sub("_", text)[:limit]


_HOST = None


def host_tag() -> str:
    """This host's name as temporary names carry it: letters, digits and ``_``, at most 40."""
    global _HOST
    if _HOST is None:
        import socket

        _HOST = "".join(c if c.isalnum() else "_" for c in socket.gethostname())[:40] or "host"
    return _HOST


def process_tag() -> str:
    """``<host>-<pid>``: the process that writes a temporary, in its name."""
    return f"{host_tag()}-{os.getpid()}"


def _new_token() -> str:
    # (os.urandom is what secrets.token_hex uses; importing secrets costs hashlib and hmac)
    return os.urandom(_TOKEN_HEX // 2).hex()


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
        self._tmp_stem = f".{_safe(final.stem, _STEM_MAX)}{TMP_TOKEN}{process_tag()}-{token}"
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
# what killed runs left


def _start_time(pid: int) -> float | None:
    """When process ``pid`` started (seconds since the epoch; Linux), or None."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            fields = fh.read().rsplit(b")", 1)[1].split()
        with open("/proc/stat", "rb") as fh:
            boot = next(float(line.split()[1]) for line in fh if line.startswith(b"btime"))
        return boot + int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration, AttributeError):
        return None


def process_gone(host: str | None, pid: str | int | None, newest: float, now: float) -> bool:
    """Whether the process that named a file ``<host>-<pid>`` (written last at ``newest``) no
    longer runs: on this host, its pid is free or belongs to a process started after that;
    elsewhere (or without host and pid) we cannot know: gone once the files are a day old."""
    if host is None or pid is None or host != host_tag():
        return now - newest > STALE_AGE_S
    pid = int(pid)
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:  # it exists (another user's, say)
        pass
    if os.name == "nt":  # pragma: no cover - (os.kill(pid, 0) would end a process there)
        return False
    started = _start_time(pid)
    return started is not None and started > newest + 2.0


def remove_stale_temporaries(folder, max_age_s: float | None = None) -> list[Path]:
    """Remove our temporaries in ``folder`` left by a killed run; returns what was removed.

    Only regular files of this user whose name is exactly one of ours
    (``.<stem>.tinbuild-tmp-<host>-<pid>-<12 hex digits><ext>``, with a library's ``-journal``
    and the like) are removed, a token's files all together, once their process is gone
    (:func:`process_gone`); a folder, a symlink, another program's or user's file, or the
    temporary of a run still at work is never touched. ``max_age_s``: instead, remove every
    token of ours whose files were all last modified longer ago than that. Errors are ignored.
    """
    folder = os.fspath(folder)
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return []
    now = time.time()
    groups: dict[tuple, list[tuple[str, bool, float]]] = {}
    for entry in entries:
        m = _TMP_NAME.fullmatch(entry.name)
        if m is None:
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        mine = stat.S_ISREG(st.st_mode)
        if mine and hasattr(os, "getuid") and st.st_uid != os.getuid():
            mine = False  # another user's run: not ours to judge
        key = (m["host"], m["pid"], m["token"])
        groups.setdefault(key, []).append((entry.path, mine, st.st_mtime))
    removed = []
    for (host, pid, _), files in groups.items():
        if not all(mine for _, mine, _ in files):
            continue
        newest = max(t for _, _, t in files)
        if max_age_s is not None:
            stale = now - newest > max_age_s
        else:
            stale = process_gone(host, pid, newest, now)
        if not stale:
            continue
        for path, _, _ in files:
            with contextlib.suppress(OSError):
                os.unlink(path)
                removed.append(Path(path))
    return removed


#: folder -> time.monotonic() when it was last recovered: a batch validates thousands of tiles
#: writing to one folder, which is looked through again only after 2 s
_RECOVERED: dict[str, float] = {}
_RESCAN_S = 2.0


def recover_folder(folder, again: bool = False) -> list[Path]:
    """Put right what killed runs left in ``folder``: undo the commits they were in the middle
    of (their journals, :func:`_roll_back`), then remove their temporaries
    (:func:`remove_stale_temporaries`). Returns the files removed or put back. Errors are
    ignored; a folder recovered less than 2 s ago (``again``: False) is not looked through
    again."""
    folder = os.path.abspath(os.fspath(folder))
    last = _RECOVERED.get(folder)
    if not again and last is not None and time.monotonic() - last < _RESCAN_S:
        return []
    changed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return []
    now = time.time()
    for name in names:
        m = _JOURNAL_NAME.fullmatch(name)
        if m is None:
            continue
        path = os.path.join(folder, name)
        try:
            st = os.lstat(path)
        except OSError:
            continue
        if not stat.S_ISREG(st.st_mode) or (hasattr(os, "getuid") and st.st_uid != os.getuid()):
            continue
        if process_gone(m["host"], m["pid"], st.st_mtime, now):
            changed += _recover_journal(path, m["kind"] == "pointer")
    changed += remove_stale_temporaries(folder)
    _RECOVERED[folder] = time.monotonic()
    return changed


def _recover_journal(path: str, pointer: bool) -> list[Path]:
    """A journal of a killed commit: the commit undone (a pointer whose journal is gone: the
    commit was complete, only the pointer is left)."""
    try:
        with open(path, encoding="utf-8") as fh:
            record = json.load(fh)
    except (OSError, ValueError):
        record = None  # cut short while it was written: nothing was renamed yet
    if pointer:
        journal = record.get("journal") if isinstance(record, dict) else None
        with contextlib.suppress(OSError):
            os.unlink(path)
        if journal and os.path.lexists(journal):
            return _recover_journal(journal, False)
        return []
    changed = _roll_back(record) if isinstance(record, dict) else []
    for other in (record or {}).get("pointers", []) if isinstance(record, dict) else []:
        with contextlib.suppress(OSError, TypeError):
            os.unlink(other)
    with contextlib.suppress(OSError):
        os.unlink(path)
    return changed


def _identity(st: os.stat_result) -> list[int]:
    return [st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns]


def _is(path: str, identity) -> bool:
    """Whether ``path`` is the very file that had ``identity`` (not another one since)."""
    try:
        return _identity(os.lstat(path)) == list(identity)
    except OSError:
        return False


def _roll_back(record: dict) -> list[Path]:
    """Undo a killed commit from its journal: each new file the journal names that is still in
    place (the same device, inode, size and time) is removed, each old file set aside is put
    back, and the temporaries go. A file that is not the one the commit placed is left alone."""
    changed = []
    try:
        moves = [(m["tmp"], m["final"], m["backup"], m["identity"]) for m in record["moves"]]
        aside = [(m["path"], m["backup"]) for m in record.get("leftovers", [])]
    except (KeyError, TypeError):
        return changed
    for path, backup in reversed(aside):
        if os.path.lexists(backup) and not os.path.lexists(path):
            with contextlib.suppress(OSError):
                os.rename(backup, path)
                changed.append(Path(path))
    for tmp, final, backup, identity in reversed(moves):
        with contextlib.suppress(OSError):
            if _is(final, identity):  # ours, renamed into place
                if os.path.lexists(backup):
                    os.replace(backup, final)  # the old file back
                else:
                    os.unlink(final)
                changed.append(Path(final))
            elif os.path.lexists(backup):
                if not os.path.lexists(final):
                    os.rename(backup, final)  # set aside by a rename: back
                    changed.append(Path(final))
                else:
                    os.unlink(backup)  # a link to the old file, which is still in place
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    return changed


# --------------------------------------------------------------------------------------------
# the run's scope: what the command's main thread cleans up when it abandons the run


class Scope:
    """The temporaries and commits of one run (the command runs it in a thread of its own,
    :func:`scoped`). ``committed`` lists the outputs renamed into place (main files, in
    order); :func:`abandon` removes every temporary file of the scope's outputs and refuses
    its later commits."""

    def __init__(self):
        self.lock = threading.Lock()  # held by each commit, and by abandon()
        self.abandoned = False
        self.targets: set[AtomicTarget] = set()
        self.folders: set[str] = set()  # other temporary folders (a batch's bins)
        self.committed: list[Path] = []
        self.tallies: list[CommitTally] = []  # commits made for the run elsewhere (tiles)
        self.tallied: int | None = None  # their units on disk, once abandoned

    def check(self) -> None:
        if self.abandoned:
            raise Cancelled("cancelled")


class CommitTally:
    """The units of work (a batch's tiles) that committed outputs for a run, counted as they
    commit -- in this thread, in another, or in worker processes -- and refused once the run
    is abandoned: :func:`abandon` closes the tallies of its scope (:attr:`Scope.tallies`) and
    so learns how many units are on disk, exactly (a commit in progress ends first, no other
    starts). A unit's commits happen inside :func:`tallied` (one count per unit, however many
    commits it makes). :meth:`shared` makes the tally live in shared memory, for worker
    processes (pass it to them when they are started)."""

    #: Seconds a commit waits for the tally's lock (held by another commit, or by a process
    #: killed in one) before it is refused.
    WAIT_S = 10.0

    def __init__(self):
        self._lock = threading.Lock()
        self._state = [0, 0]  # closed, units committed

    def shared(self, context) -> CommitTally:
        """The tally in shared memory of ``context`` (a multiprocessing context), for worker
        processes started from it; its count so far carried over."""
        self._lock, state = context.Lock(), context.RawArray("q", 2)
        state[:] = list(self._state)
        self._state = state
        return self

    @property
    def count(self) -> int:
        return int(self._state[1])

    def close(self, wait_s: float = 5.0) -> int:
        """Refuse every later commit (after one in progress, at most ``wait_s`` seconds);
        the units committed."""
        locked = self._lock.acquire(timeout=wait_s)
        try:
            self._state[0] = 1
            return self.count
        finally:
            if locked:
                self._lock.release()

    @contextlib.contextmanager
    def _admit(self, unit: list) -> Iterator[None]:
        if not self._lock.acquire(timeout=self.WAIT_S):
            raise Cancelled("cancelled")
        try:
            if self._state[0]:
                raise Cancelled("cancelled")
            yield
            if not unit[0]:  # the unit's first commit
                unit[0] = True
                self._state[1] += 1
        finally:
            self._lock.release()


_TALLY: contextvars.ContextVar[tuple[CommitTally, list] | None] = contextvars.ContextVar(
    "tinbuild_tally", default=None
)


@contextlib.contextmanager
def tallied(tally: CommitTally | None) -> Iterator[None]:
    """The commits inside the block (in this thread) are one unit of ``tally``: counted once,
    refused once it is closed."""
    if tally is None:
        yield
        return
    token = _TALLY.set((tally, [False]))
    try:
        yield
    finally:
        _TALLY.reset(token)


_PROCESS_SCOPE = Scope()
_SCOPE: contextvars.ContextVar[Scope | None] = contextvars.ContextVar(
    "tinbuild_scope", default=None
)


def current_scope() -> Scope:
    """The scope of this thread's run (:func:`scoped`), else the process's."""
    return _SCOPE.get() or _PROCESS_SCOPE


@contextlib.contextmanager
def scoped(scope: Scope) -> Iterator[Scope]:
    """The outputs written inside the block (in this thread) belong to ``scope``."""
    token = _SCOPE.set(scope)
    try:
        yield scope
    finally:
        _SCOPE.reset(token)


_SEAL = threading.Lock()
_SEALED = [False]


def seal_process() -> None:
    """From now on no writer of this process creates a file (:func:`create_file`): the command
    is about to end after abandoning its run, whose writer threads may still be running. A
    file one of them created after the last clean-up was left behind (a SIGTERM at the start
    of a shapefile write left ``.big.tinbuild-tmp-….dbf``: the writer thread took the GIL
    back between the clean-up's listing and the process's exit, and opened its ``.dbf``)."""
    with _SEAL:
        _SEALED[0] = True


def create_file(path, mode: str = "wb", **kwargs):
    """``open(path, mode)`` for a writer's new file: refused (:class:`Cancelled`) once the
    process is sealed (:func:`seal_process`); the name exists when this returns, inside the
    lock the seal takes, so the clean-up after the seal sees it."""
    with _SEAL:
        if _SEALED[0]:
            raise Cancelled("the run was abandoned")
        return open(path, mode, **kwargs)


def abandon(scope: Scope, wait_s: float = 5.0) -> list[Path]:
    """Give up the run of ``scope`` from another thread (its own may be stuck in a kernel or in
    GDAL): wait for a commit in progress (at most ``wait_s``), refuse every later one and every
    new output, and remove the temporary files of its outputs and its temporary folders.
    Returns what was removed. A file its writer makes after this is named after the process
    (:func:`remove_stale_temporaries` removes it once the process is gone)."""
    locked = scope.lock.acquire(timeout=wait_s)
    try:
        scope.abandoned = True
        tallies = list(scope.tallies)
        if tallies:
            scope.tallied = sum(tally.close(wait_s) for tally in tallies)
        return remove_temporaries(scope)
    finally:
        if locked:
            scope.lock.release()


def remove_temporaries(scope: Scope) -> list[Path]:
    """Remove the temporary files of ``scope``'s outputs and its temporary folders (what
    :func:`abandon` removes; again just before the process ends: the abandoned run's writer
    may have made more since)."""
    removed = []
    for target in list(scope.targets):
        for path in target.temporary_files():
            with contextlib.suppress(OSError):
                os.unlink(path)
                removed.append(path)
    for folder in list(scope.folders):
        shutil.rmtree(folder, ignore_errors=True)
        removed.append(Path(folder))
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

    def __init__(self, target: AtomicTarget, overwrite: bool, stale: tuple[str, ...],
                 scope: Scope | None = None):  # fmt: skip
        self.target = target
        self.overwrite = overwrite
        self.scope = scope or current_scope()
        t = target
        self.produced = [ext for ext in t.sidecars if os.path.exists(t.sidecar(ext))]
        if not os.path.exists(t.tmp):
            raise OutputError(f"internal error: the writer produced no {t.final.name}")
        # sidecars first, the main file last
        self.moves = [(ext, t.sidecar(ext), t.final_sidecar(ext)) for ext in self.produced]
        self.moves.append(("", t.tmp, t.final))
        missing = [ext for ext in t.sidecars if ext not in self.produced]
        #: (ext, path) of the old dataset's files that the new one does not have
        self.leftovers = [(ext, t.final_sidecar(ext)) for ext in missing + list(stale)]

    def check(self) -> None:
        for _, tmp, final in self.moves:
            if not os.path.exists(tmp):
                raise OutputError(f"cannot write {final}: its temporary file {tmp.name} is gone")
            check_replaceable(final)
            if not self.overwrite and os.path.lexists(final):
                raise _exists_error(final)

    def aside(self) -> list[tuple[Path, Path]]:
        """(path, where it waits) of the old dataset's leftovers that are there."""
        return [(path, self.target._backup(ext)) for ext, path in self.leftovers
                if os.path.lexists(path) and not os.path.isdir(path)]  # fmt: skip

    def discard(self, keep: Iterable[Path] = ()) -> None:
        keep = set(keep)
        _remove_quietly(f for f in self.target.temporary_files() if f not in keep)
        self.scope.targets.discard(self.target)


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


class _Journal:
    """A commit's journal: every rename, the identity of each new file, where each old file
    waits; written before the first rename, removed once the last is done (the moment the
    commit is complete). A run killed in between leaves it for :func:`recover_folder`."""

    def __init__(self, pending: list[_Pending], aside: list[tuple[Path, Path]]):
        token = _new_token()
        name = f"{_JOURNAL_PREFIX}{process_tag()}-{token}"
        folders = list(dict.fromkeys(m[2].parent for p in pending for m in p.moves))
        self.path = folders[0] / (name + ".json")
        self.pointers = [folder / (name + ".pointer") for folder in folders[1:]]
        moves = [{"tmp": os.fspath(tmp), "final": os.fspath(final),
                  "backup": os.fspath(p.target._backup(ext)), "identity": _identity(os.lstat(tmp))}
                 for p in pending for ext, tmp, final in p.moves]  # fmt: skip
        record = {
            "version": 1,
            "moves": moves,
            "pointers": [os.fspath(q) for q in self.pointers],
            "leftovers": [{"path": os.fspath(a), "backup": os.fspath(b)} for a, b in aside],
        }
        self.written: list[Path] = []
        try:
            self._write(self.path, record)
            for q in self.pointers:
                self._write(q, {"journal": os.fspath(self.path)})
        except BaseException:
            self.remove()
            raise

    def _write(self, path: Path, record: dict) -> None:
        with open(path, "x", encoding="utf-8") as fh:
            self.written.append(path)
            fh.write(json.dumps(record))  # (json.dump's Python encoder leaves reference cycles)

    def remove(self) -> None:
        """The journal first (the commit is complete, or undone), then its pointers."""
        _remove_quietly(self.written)


def _needs_journal(pending: list[_Pending], aside: list) -> bool:
    """A commit that a kill can leave half done: more than one rename, an old file replaced or
    an old leftover removed (one new file renamed into an empty place is all or nothing)."""
    moves = [m for p in pending for m in p.moves]
    return len(moves) > 1 or bool(aside) or any(os.path.lexists(m[2]) for m in moves)


def _commit(pending: list[_Pending]) -> list[Path]:
    """Rename every pending output into place, all or none; returns the final main paths.
    Refused (:class:`~tinbuild.errors.Cancelled`) once the run's scope was abandoned, or the
    tally its unit counts in (:func:`tallied`) was closed."""
    scope = pending[0].scope
    unit = _TALLY.get()
    try:
        with scope.lock, unit[0]._admit(unit[1]) if unit else contextlib.nullcontext():
            if scope.abandoned:
                raise Cancelled("cancelled")
            done = _commit_now(pending)
            if scope is not _PROCESS_SCOPE:  # (a long-lived process would keep every name)
                scope.committed.extend(done)
            return done
    except Cancelled:
        for p in pending:
            p.discard()
        raise


def _commit_now(pending: list[_Pending]) -> list[Path]:
    done: list[tuple[Path, Path | None]] = []
    backups: list[Path] = []
    aside: list[tuple[Path, Path]] = []
    current = journal = None
    try:
        for p in pending:  # every refusal before the first rename
            p.check()
        planned = [a for p in pending for a in p.aside()]
        if _needs_journal(pending, planned):
            journal = _Journal(pending, planned)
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
        # the old datasets' leftovers wait aside until every new dataset is complete
        for path, backup in planned:
            current = path
            with contextlib.suppress(FileNotFoundError):
                os.replace(path, backup)
                aside.append((path, backup))
    except BaseException as exc:
        lost = _undo(done)
        for path, backup in reversed(aside):
            with contextlib.suppress(OSError):
                os.replace(backup, path)
        # a backup whose restore failed is the only copy of the old file: it stays
        kept = {backup for _, backup in lost if backup is not None}
        if journal is not None and not lost:
            journal.remove()
        for p in pending:
            p.discard(keep=kept)
        if isinstance(exc, OSError):
            reason = exc.strerror or str(exc)
            tail = ""
            if lost:
                tail = " (could not put back " + ", ".join(str(f) for f, _ in lost) + ")"
            raise OutputError(f"cannot write {current}: {reason}{tail}") from exc
        raise
    if journal is not None:
        journal.remove()  # the commit is complete
    _remove_quietly(backups + [b for _, b in aside])
    for p in pending:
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
    scope = current_scope()
    scope.check()
    recover_folder(os.path.dirname(os.path.abspath(os.fspath(path))))
    final = check_output_path(path, overwrite=overwrite, sidecars=sidecars)
    target = AtomicTarget(final, _new_token(), sidecars)
    scope.targets.add(target)
    try:
        yield target
    except BaseException as exc:
        full = isinstance(exc, Exception) and _is_write_failure(exc)
        full = full and is_disk_full(exc, final.parent)  # before the temporaries go
        _remove_quietly(target.temporary_files())
        scope.targets.discard(target)
        if full:
            raise no_space_error(final) from exc
        if isinstance(exc, OSError):
            reason = exc.strerror or str(exc)
            raise OutputError(f"cannot write {final}: {reason}") from exc
        raise
    try:
        item = _Pending(target, overwrite, stale, scope)
    except BaseException:
        _remove_quietly(target.temporary_files())
        scope.targets.discard(target)
        raise
    group = _GROUP.get()
    if group is not None:
        group._add(item)
        return
    _commit([item])
