"""Package the QGIS plugin as the zip that QGIS's Plugins > Manage and Install Plugins > Install
from ZIP takes: ``tinbuild_processing/`` at the top of the archive, without caches.

    python3 qgis_plugin/package.py            # writes dist/tinbuild_processing.zip
    python3 qgis_plugin/package.py -o x.zip   # elsewhere

Standard library only; runs with any Python 3.
"""

from __future__ import annotations

import argparse
import os
import sys
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
PLUGIN = "tinbuild_processing"
SKIP_DIRS = {"__pycache__", ".pytest_cache", ".ruff_cache"}
SKIP_SUFFIXES = (".pyc", ".pyo", "~")


def plugin_files(root: str = HERE) -> list[tuple[str, str]]:
    """(path on disk, name in the zip) of every file of the plugin, sorted."""
    files = []
    for folder, dirs, names in os.walk(os.path.join(root, PLUGIN)):
        dirs[:] = sorted(d for d in dirs if d not in SKIP_DIRS and not d.startswith("."))
        for name in sorted(names):
            if name.startswith(".") or name.endswith(SKIP_SUFFIXES):
                continue
            path = os.path.join(folder, name)
            files.append((path, os.path.relpath(path, root).replace(os.sep, "/")))
    return files


def build(output: str) -> str:
    """Write the zip atomically (a temporary file renamed into place) and return its path."""
    output = os.path.abspath(output)
    os.makedirs(os.path.dirname(output), exist_ok=True)
    temporary = output + ".part"
    try:
        with zipfile.ZipFile(temporary, "w", zipfile.ZIP_DEFLATED) as zf:
            for path, name in plugin_files():
                zf.write(path, name)
        os.replace(temporary, output)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)
    return output


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    default = os.path.join(os.path.dirname(HERE), "dist", PLUGIN + ".zip")
    parser.add_argument("-o", "--output", default=default, help="the zip to write (%(default)s)")
    args = parser.parse_args(argv)
    print(build(args.output))
    return 0


if __name__ == "__main__":
    sys.exit(main())
