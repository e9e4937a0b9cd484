"""The examples of the README and of the documentation site, as a test runs them.

Every fenced block of a page has a language. ``sh`` and ``python`` blocks are examples: they run,
in the order of the page, in one folder per page (``sample_data/`` linked into it, as at the
repository root), so a later example may use what an earlier one wrote. Other languages
(``text``, ``console``, ``json``, ``xml``, ``ini``) show something and are not run.

- ``sh``: each command (a line, with ``\\`` continuations joined) runs in ``bash`` and must exit
  0, or the status its trailing comment names (``# exit 1``); a block that starts with a
  ``#!`` line runs as one script. Commands ending with ``&`` start a background process, which
  is stopped when the page is done (a Dask scheduler and its workers).
- ``python``: the block runs in a fresh namespace; what it prints is kept for the test that
  checks it.

A block the suite cannot run here says why in an HTML comment on the line before it:
``<!-- example: not run here (reason) -->``; the reasons are listed by the tests.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

#: Languages of blocks that show something and are never run.
SHOWN = {"text", "console", "json", "xml", "ini", "yaml", "toml"}
RUN = {"sh", "python"}

_FENCE = re.compile(
    r"^(?P<indent> *)```(?P<lang>[\w-]*)[^\n]*\n(?P<body>.*?)^(?P=indent)```[ \t]*$", re.S | re.M
)
_SKIP = re.compile(r"<!--\s*example:\s*not run here\s*\((?P<why>[^)]+)\)\s*-->\s*$")


@dataclass
class Block:
    page: str  # the file, relative to the repository
    line: int  # where the block starts (1-based)
    lang: str
    code: str
    skip: str | None = None  # why it is not run


@dataclass
class PageRun:
    """What running a page's examples left: its folder and each python block's output."""

    folder: Path
    printed: list = field(default_factory=list)  # (block, stdout) of each python block


def pages() -> list[str]:
    """The README and every page of the site (docs/, but for the notes kept out of the nav)."""
    out = ["README.md"]
    for path in sorted((REPO / "docs").rglob("*.md")):
        rel = path.relative_to(REPO).as_posix()
        if not rel.startswith("docs/notes/"):
            out.append(rel)
    return out


def blocks(page: str) -> list[Block]:
    text = (REPO / page).read_text(encoding="utf-8")
    out = []
    for m in _FENCE.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        before = text[: m.start()].rstrip("\n").rsplit("\n", 1)[-1]
        skip = _SKIP.search(before)
        body = m.group("body")
        if m.group("indent"):
            body = "\n".join(row[len(m.group("indent")) :] for row in body.split("\n"))
        out.append(Block(page, line, m.group("lang"), body, skip.group("why") if skip else None))
    return out


def commands(code: str) -> list[tuple[str, int]]:
    """The commands of an ``sh`` block and the exit status each must give."""
    joined = re.sub(r"\\\n\s*", " ", code)
    out = []
    for line in joined.splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        status = 0
        m = re.search(r"#\s*exit\s+(\d+)\s*$", line)
        if m:
            status = int(m.group(1))
        out.append((line, status))
    return out


def _env(folder: Path) -> dict:
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([os.path.dirname(sys.executable), env.get("PATH", "")])
    env["TINBUILD_CACHE_DIR"] = str(folder / ".tinbuild-cache")
    env.pop("PYTHONPATH", None)
    return env


def run_page(page: str, folder: Path) -> PageRun:
    """Run every example of ``page`` in ``folder``; raise AssertionError at the first failure,
    naming the page, the line and what the command said."""
    for name in ("sample_data", "qgis_plugin"):  # as at the repository root
        os.symlink(REPO / name, folder / name)
    result = PageRun(folder)
    background: list[subprocess.Popen] = []
    env = _env(folder)
    try:
        for block in blocks(page):
            if block.skip or block.lang not in RUN:
                continue
            if block.lang == "python":
                result.printed.append((block, _python(block, folder)))
            elif block.code.startswith("#!"):
                _shell(block, block.code, 0, folder, env, background)
            else:
                for command, status in commands(block.code):
                    _shell(block, command, status, folder, env, background)
    finally:
        for proc in background:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in background:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    return result


def _shell(block: Block, command: str, status: int, folder: Path, env, background) -> None:
    if command.rstrip().endswith("&") and not command.rstrip().endswith("&&"):
        proc = subprocess.Popen(["bash", "-c", command.rstrip()[:-1]], cwd=folder, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)  # fmt: skip
        background.append(proc)
        return
    done = subprocess.run(["bash", "-c", command], cwd=folder, env=env, capture_output=True,
                          text=True, timeout=600)  # fmt: skip
    if done.returncode != status:
        raise AssertionError(
            f"{block.page}:{block.line}: `{command.strip()}` exited {done.returncode}, not "
            f"{status}\n--- stdout\n{done.stdout[-3000:]}\n--- stderr\n{done.stderr[-3000:]}"
        )
    if "Traceback (most recent call last)" in done.stderr:
        raise AssertionError(f"{block.page}:{block.line}: `{command.strip()}` printed a "
                             f"traceback:\n{done.stderr[-3000:]}")  # fmt: skip


def _python(block: Block, folder: Path) -> str:
    out = io.StringIO()
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stdout(out):
            exec(compile(block.code, f"{block.page}:{block.line}", "exec"), {"__name__": "__doc__"})
    finally:
        os.chdir(cwd)
    return out.getvalue()
