"""The compiled kernels come with the install (issue 23).

``pip install .`` builds a wheel whose build compiles every kernel into
``tinbuild/_compiled`` (setup.py, tinbuild._warm); tinbuild._shipped reads those entries
first. Two kinds of tests:

- on the install under test (CI installs the project into a fresh venv exactly as the README
  says, then runs this suite against it): every kernel of the package was compiled at build
  time, and a 20,000-point job (CSV -> TIN and DEM, LAS -> DEM) compiles none (numba's compile
  events and the dispatchers' cache statistics, not timings). Skipped when tinbuild is
  imported from the source tree (an editable install ships nothing: its first runs compile).
- on any tree: the lookup order of the shipped folder and numba's own cache, and the check that
  names a kernel no warm-up run compiles.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import tinbuild
from tinbuild import _jit, _warm

REPO = Path(__file__).resolve().parents[1]
PACKAGE = Path(tinbuild.__file__).resolve().parent
FROM_SOURCE = PACKAGE == (REPO / "src" / "tinbuild").resolve()

installed = pytest.mark.skipif(
    FROM_SOURCE,
    reason="tinbuild is imported from the source tree (editable install): nothing is shipped",
)


def _manifest() -> dict:
    path = PACKAGE / "_compiled" / "MANIFEST.json"
    assert path.exists(), (
        f"{path} is missing: this install of tinbuild holds no compiled kernels (was it built "
        "with setup.py's warm-up?)"
    )
    return json.loads(path.read_text())


@installed
def test_every_kernel_of_the_package_is_shipped():
    manifest = _manifest()
    assert manifest["unshipped"] == [], (
        "kernels no warm-up run compiles (they would compile on a user's first run; add a run "
        f"that reaches them to tinbuild._warm.PARTS): {manifest['unshipped']}"
    )
    every = set(_warm.kernels())
    known = set(manifest["kernels"]) | set(manifest["inlined"])
    assert every <= known, f"kernels the shipped manifest does not know: {sorted(every - known)}"


_JOB = """
import json, sys
from numba.core import event
compiled = []

class Compiles(event.Listener):
    def on_start(self, ev):
        d = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
        f = getattr(d, "py_func", None)
        if f is not None and f.__module__.startswith("tinbuild."):
            compiled.append(f.__module__ + "." + f.__qualname__)
    def on_end(self, ev):
        pass

event.register("numba:compile", Compiles())
from tinbuild.cli.main import main
for args in json.loads(sys.argv[1]):
    try:
        main(args + ["-q"])
    except SystemExit as e:
        if e.code:
            raise
from tinbuild import _warm
misses = {name: sum(k._dispatcher._cache_misses.values())
          for name, k in _warm.kernels().items() if k._dispatcher is not None}
print(json.dumps({"compiled": sorted(set(compiled)),
                  "misses": {k: v for k, v in misses.items() if v},
                  "loaded": sum(1 for k in _warm.kernels().values() if k._dispatcher is not None
                                and k._dispatcher._cache_hits)}))
"""


def _points(tmp_path, n=20_000):
    from tinbuild.io.warm_inputs import write_las

    rng = np.random.default_rng(5)
    x, y = rng.uniform(0, 1500, n), rng.uniform(0, 1500, n)
    z = 50 + 3 * np.sin(x / 70) + 2 * np.cos(y / 110)
    csv = tmp_path / "survey.csv"
    np.savetxt(csv, np.column_stack([x, y, z]), fmt="%.3f", delimiter=",", header="x,y,z",
               comments="")  # fmt: skip
    write_las(str(tmp_path / "survey.laz"), x, y, z)
    return csv, tmp_path / "survey.laz"


@installed
def test_a_20000_point_job_compiles_no_kernel(tmp_path):
    """A fresh user (empty home, an empty NUMBA_CACHE_DIR so that nothing but the shipped
    entries can serve): CSV -> TIN GeoPackage, its 1 m DEM, LAZ -> DEM; not one tinbuild kernel
    compiles, and no dispatcher misses the cache."""
    csv, laz = _points(tmp_path)
    runs = [
        [str(csv), "-o", str(tmp_path / "tin.gpkg")],
        [str(csv), "-o", str(tmp_path / "dem.tif"), "--res", "1"],
        [str(laz), "-o", str(tmp_path / "lidar.tif"), "--res", "1"],
    ]
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "TINBUILD_K"))}
    env.update(HOME=str(home), NUMBA_CACHE_DIR=str(tmp_path / "empty-cache"))
    env.pop("PYTHONPATH", None)
    done = subprocess.run([sys.executable, "-c", _JOB, json.dumps(runs)], cwd=tmp_path, env=env,
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout.splitlines()[-1])
    assert got["compiled"] == [], f"kernels compiled on a first run: {got['compiled']}"
    assert got["misses"] == {}, f"kernels that missed the shipped cache: {got['misses']}"
    assert got["loaded"] >= 20  # the engine, the reader, the writers, the DEM: loaded, not compiled
    assert "compiling tinbuild's kernels" not in done.stderr


def _run(code: str, env: dict) -> dict:
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env,
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


_LOOKUP = """
import json, os, sys
import numpy as np
from tinbuild import _shipped
shipped, into = sys.argv[1], sys.argv[2]
_shipped.SHIPPED = shipped
if into:
    _shipped.ship_into(into)
from tinbuild.kernels import sort
sort.float_keys(np.arange(5.0))
if len(sys.argv) > 3:
    ro = np.arange(5.0)
    ro.flags.writeable = False  # another signature: a read-only array
    sort.float_keys(ro)
d = sort.float_keys._dispatcher
print(json.dumps({"hits": sum(d._cache_hits.values()), "misses": sum(d._cache_misses.values())}))
"""


def test_shipped_entries_are_read_first_and_new_ones_go_to_numbas_cache(tmp_path):
    """The lookup order of tinbuild._shipped.KernelCache: an entry written into the shipped
    folder (as the build does) is loaded from there by the next process, even with numba's own
    cache elsewhere and empty; a signature the folder lacks compiles and is saved in numba's
    cache, not in the shipped folder."""
    shipped, cache = tmp_path / "shipped", tmp_path / "numba-cache"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "TINBUILD_K"))}
    env.update(NUMBA_CACHE_DIR=str(cache), TINBUILD_KERNELS="numba")
    env["PYTHONPATH"] = str(PACKAGE.parent) + os.pathsep + env.get("PYTHONPATH", "")

    def code(into, both=False):
        text = _LOOKUP.replace("sys.argv[1], sys.argv[2]", f"{str(shipped)!r}, {into!r}")
        return text.replace("if len(sys.argv) > 3:", "if True:") if both else text

    built = _run(code(str(shipped)), env)
    assert built == {"hits": 0, "misses": 1}
    entries = sorted(p.name for p in shipped.rglob("*.nb?"))
    assert any(n.startswith("sort.float_keys-") and n.endswith(".nbi") for n in entries), entries
    assert not cache.exists() or not list(cache.rglob("*.nb?"))

    loaded = _run(code(""), env)
    assert loaded == {"hits": 1, "misses": 0}
    assert not cache.exists() or not list(cache.rglob("*float_keys*.nbc"))

    both = _run(code("", both=True), env)
    assert both == {"hits": 1, "misses": 1}  # the array shipped, the read-only one compiled
    assert list(cache.rglob("sort.float_keys-*.nbc"))  # ... and kept in numba's cache
    assert sorted(p.name for p in shipped.rglob("*.nb?")) == entries  # the shipped folder as built


def test_a_kernel_no_run_compiles_is_named():
    """tinbuild._warm.unshipped: a kernel is covered when compiled, or inlined into a compiled
    kernel; any other is named (the build and test_every_kernel_of_the_package_is_shipped
    report it)."""
    from tinbuild.kernels import predicates

    every = {f"tinbuild.kernels.predicates.{n}": getattr(predicates, n)
             for n in ("two_product", "split", "orient2d", "estimate", "negate")}  # fmt: skip
    assert isinstance(every["tinbuild.kernels.predicates.split"], _jit.Kernel)
    missing = _warm.unshipped({"tinbuild.kernels.predicates.two_product"}, every)
    # split is inlined into two_product: covered; orient2d is not compiled; estimate and
    # negate are inlined only into kernels not compiled here
    assert missing == [
        "tinbuild.kernels.predicates.estimate",
        "tinbuild.kernels.predicates.negate",
        "tinbuild.kernels.predicates.orient2d",
    ]
