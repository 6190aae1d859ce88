"""An independent reference solver for Fisher–KPP: Fourier pseudo-spectral method of lines.

``u_t = D u_xx + r u (1 − u)`` on a periodic interval, for given (deterministic)
``r`` and ``D``: the state is u on a uniform grid of ``modes`` points, ``u_xx``
is computed by numpy's FFT, and the ODE system is integrated by scipy's
``solve_ivp`` (DOP853, tight tolerances); the result is evaluated at the
particles by trigonometric interpolation.  Nothing here uses ssph: this is the
plugin author's second opinion, which ``ssph_core.testing.check_against_reference``
turns into reference statistics by Gauss quadrature over r.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp


def spectral_solve(u0, r, D, t, lower=0.0, upper=1.0, modes=64, rtol=1e-10, atol=1e-12):
    """Solve Fisher–KPP for a batch of growth rates and return the grid values at time ``t``.

    Parameters
    ----------
    u0 : ndarray, shape (modes, Q)
        The initial condition on the grid ``lower + (upper − lower) · j / modes``, one column per sample.
    r : ndarray, shape (Q,)
        Growth rate of each column.
    D : float or ndarray, shape (Q,)
        Diffusivity.
    t : float
        Final time (≥ 0).
    lower, upper : float
        The periodic interval.
    modes : int
        Grid points (Fourier modes).
    rtol, atol : float
        Tolerances of ``solve_ivp``.

    Returns
    -------
    ndarray, shape (modes, Q)
        u on the grid at time ``t``.
    """
    u0 = np.asarray(u0, float)
    q = u0.shape[1]
    r = np.broadcast_to(np.asarray(r, float), (q,))[None, :]
    D = np.broadcast_to(np.asarray(D, float), (q,))[None, :]
    k = 2 * np.pi * np.fft.fftfreq(modes, d=(upper - lower) / modes)        # angular wavenumbers
    k2 = (k ** 2)[:, None]

    def rhs(_, y):
        u = y.reshape(modes, q)
        uxx = np.fft.ifft(-k2 * np.fft.fft(u, axis=0), axis=0).real
        return (D * uxx + r * u * (1.0 - u)).ravel()

    if t == 0:
        return u0.copy()
    sol = solve_ivp(rhs, (0.0, float(t)), u0.ravel(), method="DOP853", rtol=rtol, atol=atol, t_eval=[float(t)])
    if not sol.success:
        raise RuntimeError(f"the pseudo-spectral reference failed: {sol.message}")
    return sol.y[:, -1].reshape(modes, q)


def interpolate(grid_values, x, lower=0.0, upper=1.0):
    """Trigonometric interpolation of periodic grid values at points ``x``.

    Parameters
    ----------
    grid_values : ndarray, shape (M, Q)
        Values on the grid ``lower + (upper − lower) · j / M``.
    x : ndarray, shape (N,)
        Where to evaluate.
    lower, upper : float
        The periodic interval.

    Returns
    -------
    ndarray, shape (N, Q)
    """
    m = grid_values.shape[0]
    coeffs = np.fft.fft(grid_values, axis=0) / m
    k = np.fft.fftfreq(m, d=1.0 / m)
    if m % 2 == 0:
        coeffs[m // 2] = 0.0        # the Nyquist mode (negligible for a resolved solution)
    phase = np.exp(2j * np.pi * np.outer((np.asarray(x, float) - lower) / (upper - lower), k))
    return (phase @ coeffs).real


def make_solver(lower=0.0, upper=1.0, modes=64):
    """The solver callback of ``check_against_reference`` for a Fisher–KPP scene on ``[lower, upper)``.

    The callback follows the kit's contract in both forms: ``solver(x, t, values, initial)``
    with ``values["r"]``, ``values["D"]`` floats (one sample; returns ``{"u": (N,)}``), or arrays
    of shape (Q,) (all quadrature nodes at once, ``vectorized=True``; returns ``{"u": (N, Q)}``).

    Parameters
    ----------
    lower, upper : float
        The scene's periodic domain.
    modes : int
        Grid points of the pseudo-spectral method.

    Returns
    -------
    callable
        ``solver(x, t, values, initial) -> {"u": array}``.
    """
    grid = lower + (upper - lower) * np.arange(modes) / modes

    def solver(x, t, values, initial):
        one = np.ndim(values["r"]) == 0
        r = np.atleast_1d(np.asarray(values["r"], float))
        u0 = np.asarray(initial["u"](grid[:, None]), float).reshape(modes, -1)
        u0 = np.broadcast_to(u0, (modes, r.size)).copy()
        u = interpolate(spectral_solve(u0, r, values["D"], t, lower, upper, modes), x[:, 0], lower, upper)
        return {"u": u[:, 0] if one else u}

    return solver
