"""The one numba configuration of tinbuild.

Every kernel is compiled with ``njit(cache=True, nogil=True)``. ``fastmath`` is never used: the
exact predicates rely on IEEE-754 round-to-nearest and on the compiler not re-associating
floating-point operations.
"""

from numba import njit

jit = njit(cache=True, nogil=True)
