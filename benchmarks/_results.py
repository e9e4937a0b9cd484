"""Benchmark results as data: each benchmark's ``--json`` writes its measurements here.

``save(bench, records, ...)`` writes ``benchmarks/results/<bench>.json``: the machine and the
moment (cores, CPU model, load average before and after, the commit measured, the command),
and one record per measurement::

    {"group": "command", "case": "1,000,000 pts -> 1000x1000", "tool": "gdal_grid",
     "seconds": 17.4, "memory_mb": null, "ref": "gdal_grid", ...}

``group`` splits a benchmark into tables, ``ref`` names the tool each row is quoted against
(as a ratio: the rows of one case were measured side by side, in one run). Extra keys are
kept and shown. ``benchmarks/make_page.py`` turns every results file into the tables and
plots of ``docs/results.md``.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
FOLDER = os.path.join(HERE, "results")


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _commit() -> str:
    try:
        out = subprocess.run(["git", "-C", HERE, "describe", "--always", "--dirty"],
                             capture_output=True, text=True, check=True)  # fmt: skip
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _rounded(value):
    return float(f"{value:.4g}") if isinstance(value, float) else value


def add_json_argument(parser) -> None:
    """The benchmarks' ``--json [FILE]`` option (no FILE: ``benchmarks/results/<bench>.json``)."""
    parser.add_argument("--json", nargs="?", const="", metavar="FILE",
                        help="also write the results as data for benchmarks/make_page.py, to "
                        "benchmarks/results/<bench>.json or FILE")  # fmt: skip


class Recorder:
    """Collects records during a benchmark; ``load_before`` is taken when it is made."""

    def __init__(self, bench: str):
        self.bench = bench
        self.records: list[dict] = []
        self.load_before = os.getloadavg()[0]
        self.started = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")

    def add(self, group: str, case: str, tool: str, seconds: float | None, *, ref: str,
            memory_mb: float | None = None, **extra) -> None:  # fmt: skip
        self.records.append({"group": group, "case": case, "tool": tool,
                             "seconds": None if seconds is None else round(float(seconds), 4),
                             "memory_mb": None if memory_mb is None else round(float(memory_mb), 1),
                             "ref": ref, **{k: _rounded(v) for k, v in extra.items()}})  # fmt: skip

    def save(self, path: str | None = None, note: str = "") -> str:
        path = path or os.path.join(FOLDER, f"{self.bench}.json")
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        data = {
            "bench": self.bench,
            "started": self.started,
            "commit": _commit(),
            "machine": {
                "cores": os.cpu_count(),
                "cpu": _cpu(),
                "python": platform.python_version(),
            },  # fmt: skip
            "load_before": round(self.load_before, 2),
            "load_after": round(os.getloadavg()[0], 2),
            "command": " ".join(
                ["python", os.path.relpath(sys.argv[0], os.path.dirname(HERE)), *sys.argv[1:]]
            ),  # fmt: skip
            "note": note,
            "records": self.records,
        }
        tmp = f"{path}.tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=1)
            fh.write("\n")
        os.replace(tmp, path)
        print(f"results: {path}", file=sys.stderr)
        return path
