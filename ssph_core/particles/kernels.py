"""SPH smoothing kernels W(r; h) and dW/dr in 1, 2 and 3 dimensions.

Each kernel is radially symmetric, non-negative, compactly supported on
``r < support * h`` and normalised exactly (paper Eq. 7): the constants below
are the closed-form values of ``1 / ∫ f(|x|/h) dx``, checked numerically in the
tests.  Kernels are registered through the ``ssph_kernels`` hook, so a plugin
can add one.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import SceneError


def normalisation(sigma: float, h: float, power: int) -> float:
    """``sigma / h**power``, the kernel's scale factor; a SceneError where ``h**power`` is not a normal float.

    A smoothing length so small (or large) that ``h**power`` underflows to a
    denormal or zero (or overflows) would divide by zero or lose every digit.

    Parameters
    ----------
    sigma : float
        The normalisation constant of the dimension.
    h : float
        Smoothing length.
    power : int
        ``d`` for W, ``d + 1`` for dW/dr.

    Returns
    -------
    float
        ``sigma / h**power``.

    Raises
    ------
    SceneError
        Naming h and the power, and what to change.
    """
    if np.ndim(h):                      # per-pair lengths (particles.h = "adaptive"): check the extremes
        hp = np.asarray(h, float) ** power
        for value in (np.min(h), np.max(h)):
            normalisation(sigma, float(value), power)
        return sigma / hp
    try:
        hp = h ** power
    except OverflowError:
        hp = math.inf
    if not sys.float_info.min <= hp <= sys.float_info.max:
        raise SceneError(f"smoothing length h = {h:.3g}: h^{power} = {hp:.3g} is outside the normal floating-point "
                         f"range; rescale the domain (domain.lower, domain.upper) or change particles.n or "
                         f"particles.h_factor")
    return sigma / hp


@dataclass(frozen=True)
class Kernel:
    """A radial kernel ``W(r; h) = sigma_d / h^d * f(r / h)``.

    Parameters
    ----------
    name : str
        Registry name.
    support : float
        Support radius in units of h (W = 0 for r >= support * h).
    shape, dshape : callable
        ``f(q)`` and ``df/dq`` on arrays of ``q = r / h``.
    sigma : dict
        Normalisation constant per dimension (1, 2, 3).
    """

    name: str
    support: float
    shape: Callable[[np.ndarray], np.ndarray]
    dshape: Callable[[np.ndarray], np.ndarray]
    sigma: dict

    def W(self, r: np.ndarray, h: float, dim: int) -> np.ndarray:
        """Kernel value at distance ``r`` (Eq. 6-8).

        Parameters
        ----------
        r : array_like
            Distances ``|x_i - x_j|`` (any shape).
        h : float
            Smoothing length.
        dim : int
            Spatial dimension, 1, 2 or 3.

        Returns
        -------
        ndarray
            ``W(r; h)``, shaped like ``r``; 0 for ``r >= support * h``.
        """
        return normalisation(self.sigma[dim], h, dim) * self.shape(np.asarray(r, float) / h)

    def dW(self, r: np.ndarray, h: float, dim: int) -> np.ndarray:
        """Radial derivative dW/dr at distance ``r`` (used by Eq. 14, 47).

        Parameters
        ----------
        r : array_like
            Distances, as for :meth:`W`.
        h : float
            Smoothing length h > 0.
        dim : int
            Dimension of space.

        Returns
        -------
        ndarray
            ``dW/dr``, shaped like ``r`` (≤ 0 inside the support).
        """
        return normalisation(self.sigma[dim], h, dim + 1) * self.dshape(np.asarray(r, float) / h)


def _cubic(q):
    """Cubic spline shape f(q)."""
    return np.where(q < 1.0, 1.0 - 1.5 * q**2 + 0.75 * q**3,
                    np.where(q < 2.0, 0.25 * np.clip(2.0 - q, 0, None) ** 3, 0.0))


def _dcubic(q):
    """Cubic spline df/dq."""
    return np.where(q < 1.0, -3.0 * q + 2.25 * q**2,
                    np.where(q < 2.0, -0.75 * np.clip(2.0 - q, 0, None) ** 2, 0.0))


def _pos(a):
    """max(a, 0), elementwise."""
    return np.clip(a, 0.0, None)


def _wendland_1d(q):
    """1-D Wendland C2 shape f(q), support q < 2."""
    s = q / 2.0
    return _pos(1.0 - s) ** 3 * (1.0 + 3.0 * s)


def _dwendland_1d(q):
    """1-D Wendland C2 df/dq."""
    s = q / 2.0
    return 0.5 * (-12.0 * s * _pos(1.0 - s) ** 2)


def _wendland(q):
    """2-D / 3-D Wendland C2 shape f(q), support q < 2."""
    s = q / 2.0
    return _pos(1.0 - s) ** 4 * (1.0 + 4.0 * s)


def _dwendland(q):
    """2-D / 3-D Wendland C2 df/dq."""
    s = q / 2.0
    return 0.5 * (-20.0 * s * _pos(1.0 - s) ** 3)


def _quintic(q):
    """Quintic spline shape f(q), support q < 3."""
    return _pos(3.0 - q) ** 5 - 6.0 * _pos(2.0 - q) ** 5 + 15.0 * _pos(1.0 - q) ** 5


def _dquintic(q):
    """Quintic spline df/dq."""
    return -5.0 * (_pos(3.0 - q) ** 4 - 6.0 * _pos(2.0 - q) ** 4 + 15.0 * _pos(1.0 - q) ** 4)


CUBIC_SPLINE = Kernel(
    "cubic_spline", 2.0, _cubic, _dcubic,
    {1: 2.0 / 3.0, 2: 10.0 / (7.0 * math.pi), 3: 1.0 / math.pi},
)

QUINTIC = Kernel(
    "quintic", 3.0, _quintic, _dquintic,
    {1: 1.0 / 120.0, 2: 7.0 / (478.0 * math.pi), 3: 1.0 / (120.0 * math.pi)},
)


@dataclass(frozen=True)
class _WendlandC2(Kernel):
    """Wendland C2, with its own 1-D shape (``shape``/``dshape`` are the 2-D / 3-D one)."""

    def W(self, r, h, dim):
        """Kernel value, as :meth:`Kernel.W`, with the 1-D shape when ``dim == 1``."""
        f = _wendland_1d if dim == 1 else _wendland
        return normalisation(self.sigma[dim], h, dim) * f(np.asarray(r, float) / h)

    def dW(self, r, h, dim):
        """Radial derivative, as :meth:`Kernel.dW`, with the 1-D shape when ``dim == 1``."""
        f = _dwendland_1d if dim == 1 else _dwendland
        return normalisation(self.sigma[dim], h, dim + 1) * f(np.asarray(r, float) / h)


WENDLAND_C2 = _WendlandC2(
    "wendland_c2", 2.0, _wendland, _dwendland,
    {1: 5.0 / 8.0, 2: 7.0 / (4.0 * math.pi), 3: 21.0 / (16.0 * math.pi)},
)

BUILTIN_KERNELS = {k.name: k for k in (CUBIC_SPLINE, WENDLAND_C2, QUINTIC)}
