"""The build step that makes the wheel hold compiled kernels (everything else is pyproject.toml).

After the sources are copied into the build folder, ``python -m tinbuild._warm`` compiles
every numba kernel of that copy into ``tinbuild/_compiled/`` for this machine's CPU (numba
keys its cache entries by the CPU), so the first run after ``pip install .`` loads them
instead of compiling for a minute. The wheel is therefore specific to this Python and
platform (its tag says so). Editable installs (``pip install -e .``) compile nothing here:
their first runs compile what they use, into ``__pycache__``.
"""

import os
import subprocess
import sys

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.dist import Distribution


class CompiledKernels(Distribution):
    """The wheel holds machine code: tag it for this Python and platform, not py3-none-any."""

    def has_ext_modules(self):
        return True


class BuildWithKernels(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        into = os.path.join(os.path.abspath(self.build_lib), "tinbuild", "_compiled")
        env = dict(os.environ, TINBUILD_KERNELS="numba")
        # the build environment's own path (pip's isolated environment) stays after ours
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (os.path.abspath(self.build_lib), os.environ.get("PYTHONPATH")) if p
        )
        env.pop("NUMBA_CACHE_DIR", None)  # the entries go into the wheel, nowhere else
        print("tinbuild: compiling the numba kernels for this machine into the wheel "
              "(about a minute; pip shows this with -v)", flush=True)  # fmt: skip
        done = subprocess.run([sys.executable, "-m", "tinbuild._warm", "--into", into], env=env)
        if done.returncode != 0:
            # the wheel still works (a kernel not shipped compiles on first use); the tests
            # (tests/test_shipped_kernels.py) fail on the manifest's list
            print("tinbuild: WARNING: the kernels were not all compiled (see above); the first "
                  "runs compile the others", flush=True)  # fmt: skip


setup(distclass=CompiledKernels, cmdclass={"build_py": BuildWithKernels})
