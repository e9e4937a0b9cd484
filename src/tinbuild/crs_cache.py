"""A small disk cache of the facts pyproj found about a CRS definition (a ``.prj`` sidecar's
text), so that a later run with the same definition need not import pyproj (0.1 s) nor parse
and identify the definition again (0.05 s): :func:`tinbuild.crs.parse_known_crs` uses it.

The same for what GDAL says of a WKT (``kind="gdal"``: its ``to_string``, 5-12 ms of GDAL's
database search, kept by :mod:`tinbuild.io.write.raster_out`).

One JSON file per definition in :func:`folder` (``TINBUILD_CACHE_DIR``, else
``$XDG_CACHE_HOME/tinbuild`` or ``~/.cache/tinbuild``), named by a checksum of the text. A file
holds the text itself and a stamp of what computed the facts (this module's facts format,
tinbuild's version, the sources of :mod:`tinbuild.crs`, the installed pyproj and its PROJ
database, ``PROJ_DATA``/``PROJ_LIB``); a file whose text or stamp differs is not used (and is
replaced). A folder that cannot be written, a file that cannot be read or is not valid JSON:
the run computes the facts with pyproj as without a cache, and says nothing.
``TINBUILD_CACHE_DIR=""`` turns the cache off.
"""

from __future__ import annotations

import importlib.util
import json
import os
import threading
import zlib

#: bumped whenever the facts :func:`tinbuild.crs.crs_facts` computes change in meaning
FACTS_FORMAT = 1

_stamp: list = []


def folder() -> str | None:
    """The cache's folder (not created here), or None when ``TINBUILD_CACHE_DIR`` is empty."""
    explicit = os.environ.get("TINBUILD_CACHE_DIR")
    if explicit is not None:
        return explicit or None
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        home = os.path.expanduser("~")
        if home.startswith("~"):  # no home to find: no cache, not a "~" folder in the cwd
            return None
        base = os.path.join(home, ".cache")
    return os.path.join(base, "tinbuild")


def file_stamp(path: str) -> str:
    try:
        st = os.stat(path)
    except OSError:
        return "-"
    return f"{st.st_mtime_ns}:{st.st_size}"


def stamp() -> str:
    """What the facts depend on besides the text, once per process (no import of pyproj)."""
    if not _stamp:
        from tinbuild import __version__

        spec = importlib.util.find_spec("pyproj")
        source = os.path.join(os.path.dirname(os.path.abspath(__file__)), "crs.py")
        parts = [str(FACTS_FORMAT), __version__, file_stamp(source)]
        if spec is not None and spec.origin:
            here = os.path.dirname(spec.origin)
            proj_db = os.path.join(here, "proj_dir", "share", "proj", "proj.db")
            parts += [spec.origin, file_stamp(spec.origin), file_stamp(proj_db)]
        parts += [os.environ.get("PROJ_DATA", ""), os.environ.get("PROJ_LIB", "")]
        _stamp.append("|".join(parts))
    return _stamp[0]


def _path(text: str, kind: str) -> str | None:
    where = folder()
    if where is None:
        return None
    data = text.encode("utf-8", "surrogatepass")
    return os.path.join(where, f"{kind}-{zlib.crc32(data):08x}{zlib.adler32(data):08x}.json")


def load(text: str, kind: str = "crs", extra: str = "") -> dict | None:
    """The facts stored for ``text`` by the same stamp, or None. ``kind`` names what they are
    (``crs``: :func:`tinbuild.crs.crs_facts`; ``gdal``: what GDAL says of a WKT, kept by
    :mod:`tinbuild.io.write.raster_out`), ``extra`` what they depend on besides :func:`stamp`."""
    path = _path(text, kind)
    if path is None:
        return None
    try:
        with open(path, encoding="utf-8") as fh:
            entry = json.load(fh)
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(entry, dict) or entry.get("text") != text:
        return None
    if entry.get("stamp") != stamp() + extra:
        return None
    facts = entry.get("facts")
    return facts if isinstance(facts, dict) else None


def store(text: str, facts: dict, kind: str = "crs", extra: str = "") -> None:
    """Keep ``facts`` for ``text`` (written to a temporary file and renamed: a reader never sees
    half a file); any failure leaves the cache as it was."""
    path = _path(text, kind)
    if path is None:
        return
    tmp = f"{path}.{os.getpid()}-{threading.get_ident()}.tmp"  # (tiles' threads, processes)
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump({"text": text, "stamp": stamp() + extra, "facts": facts}, fh)
        os.replace(tmp, path)
    except (OSError, TypeError, ValueError):
        try:
            os.unlink(tmp)
        except OSError:
            pass
