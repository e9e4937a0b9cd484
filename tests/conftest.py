import csv
import logging
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

DATA = Path(__file__).parent / "data"

# The "compiling tinbuild's kernels once" notice (tinbuild._jit.NOTICE, level 25) depends on the
# state of the numba cache, not on the test: in-process runs never show it, so that a fresh
# checkout's first CLI test sees the same stderr as a warm one (tests/test_startup.py checks the
# notice in its own processes).
logging.getLogger("tinbuild").addFilter(lambda record: record.levelno != 25)
ROBUSTNESS = DATA / "robustness"

# A test suite started in the background by a script (``pytest ... &``, nohup, some CI runners)
# inherits SIGINT ignored, and the commands the tests start inherit it too (an ignored signal
# stays ignored across exec), so the command rightly leaves Ctrl-C ignored and the Ctrl-C tests
# saw a batch run to its end (exit 0, not 130). The tests' commands get Python's own handler.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True, scope="session")
def _private_crs_cache(tmp_path_factory):
    """tinbuild's disk cache of CRS facts (tinbuild.crs_cache) in the session's temporary
    folder, for the runs in this process and the commands it starts: tests write nowhere else."""
    import os

    saved = os.environ.get("TINBUILD_CACHE_DIR")
    os.environ["TINBUILD_CACHE_DIR"] = str(tmp_path_factory.mktemp("tinbuild-cache"))
    yield
    if saved is None:
        os.environ.pop("TINBUILD_CACHE_DIR", None)
    else:
        os.environ["TINBUILD_CACHE_DIR"] = saved


def robustness_cases():
    with open(ROBUSTNESS / "reference_counts.csv", newline="") as f:
        return list(csv.DictReader(f))


def load_case(name):
    """The x, y of a case, parsed with Python's float() (correctly rounded, bit-exact)."""
    with open(ROBUSTNESS / name, newline="") as f:
        rows = list(csv.reader(f))[1:]
    return np.array([[float(r[0]), float(r[1])] for r in rows], dtype=np.float64)


@pytest.fixture
def cli():
    """The tinbuild command in-process: ``cli.run(*args, code=0, cwd=None, input=None,
    stdout=None)`` runs it, asserts its exit code and returns click's Result (see
    ``cli_support.run_cli``, the plain function for module-scoped fixtures)."""
    from cli_support import Cli

    return Cli()


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def load_found(name):
    """A case found by tinbuild's own tests (tests/data/found/), parsed bit-exactly."""
    with open(DATA / "found" / name, newline="") as f:
        rows = list(csv.reader(f))[1:]
    return np.array([[float(r[0]), float(r[1])] for r in rows], dtype=np.float64)


def float_side_lengths(points, triangles):
    """(T, 3) 2D side lengths as tinbuild.trim defines them (``--max-edge``, ``--concavity`` and
    the ``max_edge`` attribute): the double ``sqrt(dx*dx + dy*dy)``, side k from vertex k to
    vertex k + 1."""
    p = np.asarray(points, dtype=np.float64)
    out = np.empty((len(triangles), 3))
    for k in range(3):
        a, b = triangles[:, k], triangles[:, (k + 1) % 3]
        dx = p[b, 0] - p[a, 0]
        dy = p[b, 1] - p[a, 1]
        out[:, k] = np.sqrt(dx * dx + dy * dy)
    return out


@pytest.fixture(scope="session")
def doc_runs(tmp_path_factory):
    """Each page run once per session (the python pages' prints are checked elsewhere too)."""
    done = {}

    from doc_examples import run_page

    def run(page: str):
        if page not in done:
            folder = tmp_path_factory.mktemp(page.replace("/", "_").replace(".md", ""))
            done[page] = run_page(page, folder)
        return done[page]

    return run
