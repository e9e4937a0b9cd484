"""The tinbuild command run in-process for the tests, through click's CliRunner.

``run_cli`` is the plain function (usable from module-scoped fixtures and from helpers); the
``cli`` fixture of ``conftest.py`` hands it to the tests as ``cli.run``.
"""

import os
import traceback

from click.testing import CliRunner

from tinbuild.cli.main import cli as command


def run_cli(*args, code=0, cwd=None, input=None, stdout=None):
    """Run ``tinbuild *args`` (each argument passed through ``str``) and return click's Result.

    ``cwd``: the folder to run in (the current one is restored afterwards). ``input``: what the
    command reads on standard input. ``code``: the exit code it must end with (``None``: not
    checked); the assertion message holds the output and any exception's traceback.
    ``stdout``: if given, what standard output must be exactly. Standard output and standard
    error are captured apart (``result.stdout``, ``result.stderr``); ``result.output`` is both,
    interleaved as a terminal shows them.
    """
    old = os.getcwd()
    if cwd is not None:
        os.chdir(cwd)
    try:
        result = CliRunner().invoke(command, [str(a) for a in args], input=input)
    finally:
        os.chdir(old)
    if code is not None:
        assert result.exit_code == code, _describe(result, code)
    if stdout is not None:
        assert result.stdout == stdout, f"standard output should be {stdout!r}:\n{result.stdout}"
    return result


def _describe(result, code):
    text = f"exit code {result.exit_code}, expected {code}; output:\n{result.output}"
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        text += "\n" + "".join(traceback.format_exception(*result.exc_info))
    return text


class Cli:
    """What the ``cli`` fixture returns: ``cli.run(...)`` is ``run_cli(...)``."""

    run = staticmethod(run_cli)
