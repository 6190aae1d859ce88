"""LLVM's SLP vectoriser for chosen numba kernels (numba leaves it off: ``NUMBA_SLP_VECTORIZE``).

The kernels of :mod:`ssph_core.stochastic.lanes` keep a block's outputs in
scalar accumulators, which only the SLP vectoriser packs into vector
registers; compiled without it they run scalar, about 3x slower.
:func:`compiled_vectorised` makes a dispatcher compile every new signature
with the vectoriser on, whoever calls it; numba's disk cache does not key on
the flag, so this is what keeps scalar code out of the cache.
"""
from __future__ import annotations

import contextlib
import threading

import numba

_LOCK = threading.RLock()


@contextlib.contextmanager
def slp_vectorised():
    """The SLP vectoriser on while numba compiles inside (one thread at a time: the flag is process-wide)."""
    with _LOCK:
        saved = numba.config.SLP_VECTORIZE
        numba.config.SLP_VECTORIZE = 1
        try:
            yield
        finally:
            numba.config.SLP_VECTORIZE = saved


def compiled_vectorised(dispatcher):
    """``dispatcher`` (a numba ``njit`` function) compiling, or loading from cache, each new signature under
    :func:`slp_vectorised`.

    numba calls a dispatcher's ``_compile_for_args`` only for argument types it has no compiled code for,
    so calls of compiled signatures pay nothing for this.
    """
    compile_for_args = dispatcher._compile_for_args

    def compile_with_slp(*args, **kwargs):
        with slp_vectorised():
            return compile_for_args(*args, **kwargs)

    dispatcher._compile_for_args = compile_with_slp
    return dispatcher
