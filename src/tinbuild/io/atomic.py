"""Atomic output: temporary files in the target folder, renamed into place at the end.

A writer never writes the user's file directly. :func:`atomic_output` hands it temporary
paths in the *same* folder as the output (so that the final :func:`os.replace` is a rename on
one file system, atomic per file), and only when the writer returns without an exception are
the temporary files renamed to their final names. On any exception -- including
``KeyboardInterrupt`` -- every temporary file is deleted and an existing output is left exactly
as it was.

A multi-file dataset (a shapefile: ``.shp .shx .dbf .prj .cpg``) is renamed sidecars first and
main file last, so that a reader that opens the main file sees it only once the rest is in
place. When an old dataset is replaced, its sidecars that the new dataset does not have (an old
``.prj``, a ``.qix`` spatial index, ...) are removed only after every new file is in place.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterable, Iterator
from pathlib import Path

from tinbuild.errors import OutputError

__all__ = ["AtomicTarget", "atomic_output", "check_output_path"]

# Files that belong to an existing shapefile-like dataset without being written by us; they go
# when the dataset is replaced (a stale spatial index would describe the old geometry).
STALE_SIDECARS = (".qix", ".sbn", ".sbx", ".qpj", ".fix", ".shp.xml")


class AtomicTarget:
    """The temporary paths of one output, handed to the writer by :func:`atomic_output`.

    ``tmp`` is the temporary main file; :meth:`sidecar` gives the temporary path of a sidecar
    (same temporary stem, another extension), ``final`` the user's path.
    """

    def __init__(self, final: Path, token: str, sidecars: tuple[str, ...]):
        self.final = final
        self.token = token
        self.sidecars = sidecars
        # The real extension stays last so that GDAL picks the driver from the temporary name.
        self._tmp_stem = f".{final.stem}.tinbuild-tmp-{token}"
        self.tmp = final.with_name(self._tmp_stem + final.suffix)

    def sidecar(self, ext: str) -> Path:
        """Temporary path of the sidecar with extension ``ext`` (for example ``".dbf"``)."""
        return self.final.with_name(self._tmp_stem + ext)

    def final_sidecar(self, ext: str) -> Path:
        """Final path of the sidecar with extension ``ext``."""
        return self.final.with_name(self.final.stem + ext)

    def temporary_files(self) -> list[Path]:
        """Every file in the target folder that carries this output's temporary token."""
        folder = self.final.parent
        try:
            names = os.listdir(folder)
        except OSError:
            return []
        return [folder / name for name in names if self._tmp_stem in name]


def check_output_path(path: str | os.PathLike, *, overwrite: bool = False, sidecars=()) -> Path:
    """Check that ``path`` may be written: folder exists and is writable, no clobbering.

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
    if not overwrite:
        existing = [final] + [final.with_name(final.stem + ext) for ext in sidecars]
        for candidate in existing:
            if os.path.lexists(candidate):
                raise OutputError(f"{candidate} exists; use --overwrite to replace it")
    return final


def _remove_quietly(paths: Iterable[Path]) -> None:
    for p in paths:
        with contextlib.suppress(FileNotFoundError, IsADirectoryError, PermissionError):
            os.unlink(p)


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
        an :class:`OutputError`.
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

    Examples
    --------
    >>> with atomic_output("tin.gpkg", overwrite=True) as target:  # doctest: +SKIP
    ...     write_something(target.tmp)
    """
    sidecars = tuple(sidecars)
    stale = tuple(e for e in stale_sidecars if e not in sidecars)
    final = check_output_path(path, overwrite=overwrite, sidecars=sidecars)
    target = AtomicTarget(final, secrets.token_hex(6), sidecars)
    try:
        yield target
        # Everything is complete: sidecars first, the main file last.
        produced = [ext for ext in sidecars if os.path.exists(target.sidecar(ext))]
        if not os.path.exists(target.tmp):
            raise OutputError(f"internal error: the writer produced no {final.name}")
        for ext in produced:
            os.replace(target.sidecar(ext), target.final_sidecar(ext))
        os.replace(target.tmp, final)
    except OSError as exc:
        _remove_quietly(target.temporary_files())
        reason = exc.strerror or str(exc)
        raise OutputError(f"cannot write {final}: {reason}") from exc
    except BaseException:
        _remove_quietly(target.temporary_files())
        raise
    # Only now, with the new dataset complete, do the old dataset's leftovers go.
    missing = [ext for ext in sidecars if ext not in produced]
    _remove_quietly(target.final_sidecar(ext) for ext in missing + list(stale))
    _remove_quietly(target.temporary_files())
