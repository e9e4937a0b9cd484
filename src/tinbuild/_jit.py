"""The one numba configuration of tinbuild.

Every kernel is compiled with ``njit(cache=True, nogil=True)``. ``fastmath`` is never used: the
exact predicates rely on IEEE-754 round-to-nearest and on the compiler not re-associating
floating-point operations.
"""

from numba import njit

jit = njit(cache=True, nogil=True)

# Tiny helpers are inlined into their callers at numba's IR level: they are then typed with the
# caller instead of being compiled (and cached) once per argument-type combination, which cuts
# the cold-cache compile time.
jit_inline = njit(cache=True, nogil=True, inline="always")
