"""Running the ``tinbuild`` command from QGIS: finding it, asking what options it has, running it
with ``--progress`` and reading its standard error as it comes.

Pure Python (no ``qgis`` import), so the tests exercise it without QGIS. What it reads on standard
error (README, "Messages and exit status"):

- ``writing NAME: 0...10...20...30...40...50...60...70...80...90...100 - done.`` -- GDAL's progress,
  one line per output, written a few characters at a time (the line ends only at ``done.``);
- ``Warning: ...`` lines; with ``-v``, plain lines saying what each phase did;
- on a data or runtime error, one ``Error: ...`` line (exit 1); on a usage error click's
  ``Usage:`` / ``Try ...`` lines, then ``Error: ...`` (exit 2);
- after SIGTERM: ``Terminate signal: stopping (again to stop at once)``, then
  ``Terminated: nothing written.`` (or ``stopped after writing ...``), exit 143.
"""

from __future__ import annotations

import codecs
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from typing import Callable, NamedTuple

#: The name looked up on PATH when the setting is empty.
DEFAULT_EXE = "tinbuild"
SETTING_PATH = (
    "Settings > Options > Processing > Providers > tinbuild > tinbuild executable (TINBUILD_EXE)"
)

_PROGRESS = re.compile(r"(?P<label>writing [^\n]+?): (?P<body>0[0-9.]*)(?P<done> - done\.)?")
_OPTION = re.compile(r"^\s+(?:-[A-Za-z], )?(--[a-z][a-z0-9-]*)(?P<rest>.*)$")
_NOISE = ("Usage: ", "Try '")


class CommandError(Exception):
    """The command failed: ``message`` is its ``Error:`` line without the prefix."""

    def __init__(self, message: str, exit_code: int | None = None):
        super().__init__(message)
        self.message = message
        self.exit_code = exit_code


class CommandCancelled(CommandError):
    """The run was cancelled (SIGTERM); ``message`` is what the command said when it stopped."""


class Event(NamedTuple):
    kind: str  # "progress", "warning", "error", "info", "stopped"
    text: str  # the message (the label for "progress")
    percent: float = 0.0


def find_executable(setting: str | None) -> str:
    """The tinbuild executable named by ``setting``: a path, or a name looked up on PATH (empty:
    ``tinbuild``). Raises CommandError saying where to set it when there is none."""
    value = (setting or "").strip() or DEFAULT_EXE
    if os.sep in value or (os.altsep and os.altsep in value):
        if os.path.isfile(value) and os.access(value, os.X_OK):
            return os.path.abspath(value)
        raise CommandError(
            f"the tinbuild executable {value} does not exist or cannot be run: fix the setting "
            f"{SETTING_PATH}"
        )
    found = shutil.which(value)
    if found is None:
        raise CommandError(
            f"{value} was not found on PATH: install tinbuild (pip install tinbuild) and set its "
            f"full path in {SETTING_PATH}"
        )
    return found


def child_environment(environ: dict | None = None) -> dict:
    """The command's environment: QGIS's own, without what would make a tinbuild installed in
    another Python (a virtual environment, pipx) load QGIS's Python instead: PYTHONHOME, and the
    PYTHONPATH entries that hold QGIS's ``qgis`` package (QGIS sets both on Windows and macOS)."""
    env = dict(os.environ if environ is None else environ)
    env.pop("PYTHONHOME", None)
    if env.get("PYTHONPATH"):
        keep = [
            p
            for p in env["PYTHONPATH"].split(os.pathsep)
            if p and not os.path.isdir(os.path.join(p, "qgis"))
        ]
        if keep:
            env["PYTHONPATH"] = os.pathsep.join(keep)
        else:
            del env["PYTHONPATH"]
    return env


_HELP_CACHE: dict[tuple, dict[str, str]] = {}


def command_options(exe: str) -> dict[str, str]:
    """The long options of ``exe --help`` with their help text (``{"--res": "..."}``), asked once
    per executable (and again when the file changes). An executable that does not answer
    ``--help`` gives ``{}``."""
    try:
        stat = os.stat(exe)
        key = (exe, stat.st_mtime_ns, stat.st_size)
    except OSError:
        key = (exe, None, None)
    if key not in _HELP_CACHE:
        try:
            done = subprocess.run(
                [exe, "--help"],
                capture_output=True,
                text=True,
                timeout=60,
                env=child_environment(),
                **_popen_flags(),
            )
            text = done.stdout if done.returncode == 0 else ""
        except (OSError, subprocess.SubprocessError):
            text = ""
        _HELP_CACHE[key] = parse_help(text)
    return _HELP_CACHE[key]


def parse_help(text: str) -> dict[str, str]:
    """``{"--option": "its help text"}`` from click's ``--help`` (continuation lines joined)."""
    options: dict[str, str] = {}
    current = None
    for line in text.splitlines():
        m = _OPTION.match(line)
        if m:
            current = m.group(1)
            rest = m.group("rest").strip()
            # "--res SIZE    Cell size ...": the metavar then two spaces or more, then the help
            parts = re.split(r"\s{2,}", rest, maxsplit=1)
            options[current] = parts[1] if len(parts) == 2 else ""
        elif current and line.startswith(" " * 6) and line.strip():
            options[current] = (options[current] + " " + line.strip()).strip()
        else:
            current = None
    return options


class StderrReader:
    """Turns the command's standard error, fed in chunks as they arrive, into :class:`Event`\\ s.

    A progress line is read while it is being written (its percentage counts the ticks so far),
    and what follows its dots on the same line (a warning, the terminate message) is a line of
    its own. ``overall`` is the progress across ``outputs`` outputs (0-100).
    """

    def __init__(self, outputs: int = 1):
        self.outputs = max(1, int(outputs))
        self.buffer = ""
        self.labels: dict[str, float] = {}  # label -> percent, in order of appearance
        self.errors: list[str] = []
        self.warnings: list[str] = []
        self.stopped: str | None = None

    @property
    def overall(self) -> float:
        total = max(self.outputs, len(self.labels))
        return min(100.0, sum(self.labels.values()) / total)

    def feed(self, text: str) -> list[Event]:
        self.buffer += text
        events: list[Event] = []
        while "\n" in self.buffer:
            line, self.buffer = self.buffer.split("\n", 1)
            events.extend(self._line(line.rstrip("\r")))
        if self.buffer:
            m = _PROGRESS.match(self.buffer)
            if m and m.end() == len(self.buffer):  # a progress line still being written
                events.extend(self._progress(m))
        return events

    def close(self) -> list[Event]:
        """The end of the stream: what is left is a last line."""
        rest, self.buffer = self.buffer, ""
        return self._line(rest) if rest.strip() else []

    def _line(self, line: str) -> list[Event]:
        m = _PROGRESS.match(line)
        if m:
            events = self._progress(m)
            rest = line[m.end() :]
            if rest.strip():
                events.extend(self._line(rest))
            return events
        text = line.strip()
        if not text or text.startswith(_NOISE):
            return []
        if text.startswith("Warning: "):
            self.warnings.append(text[len("Warning: ") :])
            return [Event("warning", self.warnings[-1])]
        if text.startswith("Error: "):
            self.errors.append(text[len("Error: ") :])
            return [Event("error", self.errors[-1])]
        if text.startswith(("Terminated: ", "Interrupted: ")):
            self.stopped = text
            return [Event("stopped", text)]
        return [Event("info", text)]

    def _progress(self, m: re.Match) -> list[Event]:
        label, body = m.group("label"), m.group("body")
        if m.group("done"):
            percent = 100.0
        else:
            # 40 ticks: a dot, or every fourth a number (10, 20, ...; one tick however many of
            # its digits have arrived); the first number is the 0 before any tick
            tokens = re.findall(r"\d+|\.", body)
            percent = min(100.0, 2.5 * (len(tokens) - 1))
        old = self.labels.get(label)
        if old is not None and percent <= old:
            return []
        self.labels[label] = percent
        return [Event("progress", label, percent)]


def _popen_flags() -> dict:
    if sys.platform == "win32":  # no console window for each run
        return {"creationflags": getattr(subprocess, "CREATE_NO_WINDOW", 0)}
    return {}


class Callbacks(NamedTuple):
    progress: Callable[[float], None]  # overall percent, 0-100
    warning: Callable[[str], None]
    info: Callable[[str], None]
    is_canceled: Callable[[], bool]


def run(
    argv: list[str],
    callbacks: Callbacks,
    outputs: int = 1,
    grace: float = 30.0,
    poll: float = 0.1,
) -> StderrReader:
    """Run ``argv`` (the executable first), reporting its standard error through ``callbacks``.

    When ``callbacks.is_canceled()`` turns true the command gets SIGTERM (it stops within about
    a second and removes its temporary files, exit 143); if it is still running after
    ``grace`` seconds, a second SIGTERM (stop now), and after another ``grace`` seconds, SIGKILL.
    Returns the reader on success; raises :class:`CommandCancelled` after a cancel and
    :class:`CommandError` (the ``Error:`` line) on any other failure.
    """
    try:
        proc = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env=child_environment(),
            **_popen_flags(),
        )
    except OSError as exc:  # not a program, a missing interpreter, ...
        raise CommandError(f"cannot run {argv[0]}: {exc.strerror or exc}; {SETTING_PATH}") from None
    chunks: queue.Queue = queue.Queue()
    thread = threading.Thread(target=_pump, args=(proc.stderr, chunks), daemon=True)
    thread.start()
    reader = StderrReader(outputs)
    decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
    stops: list[float] = []  # when each stop signal was sent
    eof = False
    while not eof:
        try:
            chunk = chunks.get(timeout=poll)
        except queue.Empty:
            chunk = b""
        if chunk is None:
            eof = True
            events = reader.feed(decoder.decode(b"", final=True)) + reader.close()
        else:
            events = reader.feed(decoder.decode(chunk))
        _dispatch(events, reader, callbacks)
        if proc.poll() is None:
            _stop_if_cancelled(proc, callbacks, stops, grace)
    thread.join()
    code = proc.wait()
    if stops or code in (128 + signal.SIGTERM, -signal.SIGTERM, -getattr(signal, "SIGKILL", 9)):
        message = reader.stopped or "Terminated: nothing written."
        if code == -getattr(signal, "SIGKILL", 9):
            message = "Killed: the command did not stop; its temporary files may remain"
        raise CommandCancelled(message, code)
    if code != 0:
        message = reader.errors[-1] if reader.errors else f"tinbuild failed (exit status {code})"
        raise CommandError(message, code)
    return reader


def _pump(stream, chunks: queue.Queue) -> None:
    """Copy ``stream`` into ``chunks`` as it arrives (None at the end)."""
    try:
        fd = stream.fileno()
        while True:
            data = os.read(fd, 4096)
            if not data:
                break
            chunks.put(data)
    finally:
        stream.close()
        chunks.put(None)


def _dispatch(events: list[Event], reader: StderrReader, callbacks: Callbacks) -> None:
    for event in events:
        if event.kind == "progress":
            callbacks.progress(reader.overall)
        elif event.kind == "warning":
            callbacks.warning(event.text)
        elif event.kind in ("info", "stopped"):
            callbacks.info(event.text)


def _stop_if_cancelled(proc, callbacks: Callbacks, stops: list[float], grace: float) -> None:
    now = time.monotonic()
    if not stops:
        if callbacks.is_canceled():
            proc.terminate()  # SIGTERM: the command stops cleanly within about a second
            stops.append(now)
    elif len(stops) == 1 and now - stops[0] > grace:
        proc.terminate()  # the second SIGTERM stops at once (still cleaning up)
        stops.append(now)
    elif len(stops) == 2 and now - stops[1] > grace:
        proc.kill()
        stops.append(now)
