"""Signalling the command in the middle of a step (tests/test_signals.py and
benchmarks/bench_signals.py): it runs in a subprocess whose named function says on a pipe when
it starts; the signal follows a moment later, and the seconds to the process's exit are
measured."""

from __future__ import annotations

import os
import subprocess
import sys
import time

#: ``module:function`` replaced by a wrapper that writes a line on the pipe ``fd`` when it is
#: called, then calls it; then the command runs.
WRAPPER = r"""
import importlib, os, sys
fd = int(sys.argv.pop(1))
module, name = sys.argv.pop(1).split(":")
mod = importlib.import_module(module)
real = getattr(mod, name)
def entered(*args, **kwargs):
    os.write(fd, b"entered\n")
    return real(*args, **kwargs)
setattr(mod, name, entered)
from tinbuild.cli.main import main
sys.exit(main())
"""


def stop_in_step(work, target: str, args, signals, delay: float = 0.3, env=None,
                 timeout: float = 120.0) -> dict:  # fmt: skip
    """Run ``tinbuild *args`` in ``work``; ``delay`` s after ``target`` started send
    ``signals`` (0.1 s apart). Returns ``reached`` (s from the start to the step, or None if
    the run ended before it), ``status`` (the exit status, "killed" after ``timeout``),
    ``seconds`` (from the first signal to the exit; None if it ended before the signal) and
    ``stderr``."""
    read, write = os.pipe()
    t_start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", WRAPPER, str(write), target, *map(str, args)],
                            cwd=work, pass_fds=(write,), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, **(env or {})))  # fmt: skip
    os.close(write)
    out = {"reached": None, "status": None, "seconds": None, "stderr": ""}
    try:
        with os.fdopen(read, "rb") as pipe:
            line = pipe.readline()  # (empty: the process ended without reaching the step)
        if line:
            out["reached"] = time.perf_counter() - t_start
            time.sleep(delay)
        if not line or proc.poll() is not None:
            out["stderr"] = proc.communicate()[1]
            out["status"] = proc.returncode
            return out
        t0 = time.perf_counter()
        for k, signum in enumerate(signals):
            if k:
                time.sleep(0.1)
            proc.send_signal(signum)
        try:
            out["stderr"] = proc.communicate(timeout=timeout)[1]
            out["status"] = proc.returncode
            out["seconds"] = time.perf_counter() - t0
        except subprocess.TimeoutExpired:
            proc.kill()
            out["stderr"] = proc.communicate()[1]
            out["status"] = "killed"
            out["seconds"] = float("inf")
        return out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def start_up_seconds() -> float:
    """The seconds a process that imports numba and the engine takes to start and end now (a
    loaded machine takes longer): the tests allow 2 s plus this."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import numba, numpy, tinbuild.kernels.sweep"],
                   check=True)  # fmt: skip
    return max(1.0, time.perf_counter() - t0)
