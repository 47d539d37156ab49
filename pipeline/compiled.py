"""numba for the compiled kernels of stage one (:mod:`pipeline.detect`, :mod:`pipeline.calibrate`)
and of the renderer (:mod:`pipeline.synthetic`).

Each of those modules keeps its numpy code as the reference and a ``USE_COMPILED`` switch of
its own (tests turn it off to compare the two); this module only says whether numba is there
and holds the one decorator they share. numba is a dependency: without it (an unusual
install) the reference code runs, with the same results.
"""

from __future__ import annotations

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; the reference runs without it
    numba = None

#: True when numba can be imported
AVAILABLE = numba is not None


def njit(fn):
    """``numba.njit(cache=True, nogil=True)`` (the function itself without numba).

    nogil: the kernels touch no Python object, and the decoding thread needs the GIL between
    frames while the detector works; cache: a new process loads the compiled code from
    ``__pycache__`` instead of compiling again.
    """
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True)(fn)
