"""numba kernels for the Galerkin product of two expanded fields.

``z_{n,k} = Σ_{i,j} E[Φ_i Φ_j Φ_k] x_{n,i} y_{n,j}`` for every particle n, with
the triple tensor stored as its non-zeros (i, j, k, value).  This is the
Galerkin projection of a quadratic term such as ``u ∂u/∂x`` (paper App. B,
B.1.2).  Compiled once and cached on disk (``cache=True``).
"""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, fastmath=False)
def _galerkin_product(x, y, ti, tj, tk, tv, out):
    n_particles = x.shape[0]
    nnz = tv.shape[0]
    for n in range(n_particles):
        for e in range(nnz):
            out[n, tk[e]] += tv[e] * x[n, ti[e]] * y[n, tj[e]]
    return out


class TripleProduct:
    """Apply the sparse triple tensor to pairs of (N, P) coefficient arrays."""

    def __init__(self, i, j, k, v, size: int):
        self.i = np.ascontiguousarray(i, np.int64)
        self.j = np.ascontiguousarray(j, np.int64)
        self.k = np.ascontiguousarray(k, np.int64)
        self.v = np.ascontiguousarray(v, np.float64)
        self.size = size

    @property
    def nnz(self) -> int:
        return int(self.v.size)

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        out = np.zeros((x.shape[0], self.size))
        return _galerkin_product(np.ascontiguousarray(x), np.ascontiguousarray(y),
                                 self.i, self.j, self.k, self.v, out)

    def compile(self) -> None:
        """Trigger (or load from cache) the compilation on a tiny input."""
        self(np.zeros((1, self.size)), np.zeros((1, self.size)))

