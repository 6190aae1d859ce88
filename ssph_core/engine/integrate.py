"""Time integrators for the coupled coefficient ODEs (paper Eq. 23, Alg. 3).

An integrator is a function ``step(rhs, t, u, dt) -> u_new``; ``rhs(t, u)``
returns ``du/dt`` for the whole state (fields × particles × columns, where the
columns are PC coefficients, Monte Carlo samples or collocation nodes).

* ``heun`` — the predictor–corrector of Alg. 3 (lines 7–22, particles fixed):
  ``ũ = u + Δt R(u)``, ``u⁺ = u + Δt/2 (R(u) + R(ũ))``.  Second order.  Not
  stable on the imaginary axis (``|1 + z + z²/2| > 1`` for ``z = iy``), so
  central SPH advection grows slowly under it.
* ``ssprk3`` — Shu–Osher strong-stability-preserving RK3.
* ``rk4`` — classical fourth-order Runge–Kutta.
"""
from __future__ import annotations

import sys
import time as _time
from typing import Callable

import numba
import numpy as np

from ..errors import Interrupted, StabilityError
from ..memory import aligned_empty
from .blas import one_blas_thread


PARALLEL_MIN_SIZE = 1 << 17     # state entries above which Heun's updates run as parallel numba loops


@numba.njit(cache=True, parallel=True)
def _euler_predictor(u, r, dt, out):
    """``out = r·dt + u`` (flat arrays), in numpy's operation order."""
    for n in numba.prange(u.size):
        out[n] = r[n] * dt + u[n]
    return out


@numba.njit(cache=True, parallel=True)
def _trapezoidal_corrector(u, r0, r1, half_dt):
    """``r0 ← (r0 + r1)·Δt/2 + u`` (flat arrays), in numpy's operation order."""
    for n in numba.prange(u.size):
        r0[n] = (r0[n] + r1[n]) * half_dt + u[n]
    return r0


def heun(rhs, t, u, dt):
    """Alg. 3: Euler predictor, trapezoidal corrector.

    Large states (2-D Burgers: 1.8 M entries) are updated in two parallel
    passes instead of five numpy passes on one core; the arithmetic is the
    same, so both paths give identical results.

    Parameters
    ----------
    rhs : callable
        ``rhs(t, u) -> du/dt`` for the whole state.
    t : float
        Time of ``u``.
    u : numpy.ndarray
        The state (fields × particles × columns, or flat: a moving run's, :func:`~.motion.augment`);
        left unchanged.
    dt : float
        The step.

    Returns
    -------
    numpy.ndarray
        The state at ``t + dt``, a new array.
    """
    r0 = rhs(t, u)
    if u.size >= PARALLEL_MIN_SIZE and u.dtype == r0.dtype == np.float64 and u.flags.c_contiguous \
            and r0.flags.c_contiguous:
        predictor = _euler_predictor(u.reshape(-1), r0.reshape(-1), float(dt), aligned_empty(u.size)).reshape(u.shape)
        r1 = np.ascontiguousarray(rhs(t + dt, predictor), np.float64)
        _trapezoidal_corrector(u.reshape(-1), r0.reshape(-1), r1.reshape(-1), 0.5 * dt)
        return r0
    predictor = r0 * dt
    predictor += u
    r0 += rhs(t + dt, predictor)
    r0 *= 0.5 * dt
    r0 += u
    return r0


def ssprk3(rhs, t, u, dt):
    """Shu–Osher SSP-RK3.

    Parameters
    ----------
    rhs, t, u, dt
        As for :func:`heun`.

    Returns
    -------
    numpy.ndarray
        ``u`` advanced by ``dt`` (third order).
    """
    u1 = u + dt * rhs(t, u)
    u2 = 0.75 * u + 0.25 * (u1 + dt * rhs(t + dt, u1))
    return u / 3.0 + 2.0 / 3.0 * (u2 + dt * rhs(t + 0.5 * dt, u2))


def rk4(rhs, t, u, dt):
    """Classical RK4.

    Parameters
    ----------
    rhs, t, u, dt : callable, float, numpy.ndarray, float
        Right-hand side, time, state and step, as for :func:`heun`.

    Returns
    -------
    numpy.ndarray
        The fourth-order update of ``u`` at ``t + dt``.
    """
    k1 = rhs(t, u)
    k2 = rhs(t + 0.5 * dt, u + 0.5 * dt * k1)
    k3 = rhs(t + 0.5 * dt, u + 0.5 * dt * k2)
    k4 = rhs(t + dt, u + dt * k3)
    return u + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def strang_split(step, rhs_rest, rhs_diffusion, substeps: int):
    """One step of Strang splitting, ``D(Δt/2) ∘ A(Δt) ∘ D(Δt/2)``, as an integrator step.

    ``D`` marches the diffusion terms alone in ``substeps`` steps of
    ``Δt / (2 substeps)`` each (they set the stable step); ``A`` is one step
    of the rest (advection, forcing) over the whole ``Δt``.  Both use the
    scene's integrator ``step``; second order in Δt like Heun itself, with a
    splitting error from the commutator of the two parts.  The returned
    function ignores the ``rhs`` it is called with.

    Parameters
    ----------
    step : callable
        The integrator, ``step(rhs, t, u, dt) -> u_new``.
    rhs_rest : callable
        ``rhs(t, u)`` of every term but the diffusion terms.
    rhs_diffusion : callable
        ``rhs(t, u)`` of the diffusion terms.
    substeps : int or callable
        Diffusion steps in each half step, or ``substeps(t, u) -> int`` asked at the start of
        every step (moving particles: :class:`~.motion.DiffusionSubsteps`).

    Returns
    -------
    callable
        ``split_step(rhs, t, u, dt) -> u_new``.
    """
    count = substeps if callable(substeps) else (lambda t, u, k=int(substeps): k)

    def split_step(_rhs, t, u, dt):
        k = count(t, u)
        h = 0.5 * dt / k
        for s in range(k):
            u = step(rhs_diffusion, t + s * h, u, h)
        u = step(rhs_rest, t, u, dt)
        for s in range(k):
            u = step(rhs_diffusion, t + 0.5 * dt + s * h, u, h)
        return u

    return split_step


BUILTIN_INTEGRATORS = {"heun": heun, "ssprk3": ssprk3, "rk4": rk4}
ORDER = {"heun": 2, "ssprk3": 3, "rk4": 4}


def time_grid(dt: float, t_end: float, snapshots: int) -> tuple[int, float, np.ndarray]:
    """Number of steps, the step actually used (t_end / n_steps) and the snapshot steps.

    Parameters
    ----------
    dt : float
        The requested step; the one used is at most this.
    t_end : float
        Final time.
    snapshots : int
        Snapshots wanted, the first at step 0 and the last at ``n_steps`` (at least 2).

    Returns
    -------
    tuple of (int, float, numpy.ndarray)
        ``n_steps``, the step ``t_end / n_steps`` and the sorted, distinct snapshot step numbers.
    """
    n_steps = max(1, int(np.ceil(t_end / dt - 1e-9)))
    snap = np.unique(np.round(np.linspace(0, n_steps, max(2, int(snapshots)))).astype(int))
    return n_steps, t_end / n_steps, snap


class Progress:
    """A one-line progress bar on stderr, shown once a run has lasted ``delay`` seconds.

    Parameters
    ----------
    label : str
        Text before the bar.
    total : int
        Step count of the whole run.
    enabled : bool
        False makes every call a no-op.
    delay : float
        Seconds before the bar first appears.
    first : int
        Steps already done before this run (a resumed run), left out of the time estimate.
    """

    def __init__(self, label: str, total: int, enabled: bool = True, delay: float = 2.0, first: int = 0):
        self.label, self.total, self.enabled, self.delay = label, total, enabled, delay
        self.first = first          # steps already done before this run (a resumed run)
        self.start = _time.perf_counter()
        self.last = 0.0
        self.shown = False

    def __call__(self, done: int):
        """Redraw the bar after ``done`` of ``total`` steps (at most every 0.25 s).

        Parameters
        ----------
        done : int
            Steps completed so far.
        """
        if not self.enabled:
            return
        now = _time.perf_counter()
        elapsed = now - self.start
        if elapsed < self.delay or (now - self.last < 0.25 and done < self.total):
            return
        self.last = now
        frac = done / self.total
        ran = (done - self.first) / max(self.total - self.first, 1)
        left = elapsed * (1 - ran) / ran if ran > 0 else float("nan")
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}%  {elapsed:6.1f}s elapsed, {left:6.1f}s left")
        sys.stderr.flush()
        self.shown = True

    def close(self):
        """End the bar's line, if the bar was shown."""
        if self.shown:
            sys.stderr.write("\n")
            sys.stderr.flush()


def integrate(rhs: Callable, u0: np.ndarray, step: Callable, dt: float, n_steps: int,
              snapshot_steps: np.ndarray, fields: tuple, integrator: str = "",
              progress: Callable[[int], None] | None = None, growth_limit: float = 1e6,
              start_step: int = 0, stored: list | None = None,
              checkpoint=None,
              scale: float | None = None, substeps: int = 1,
              rows: Callable[[np.ndarray], list] | None = None) -> list[np.ndarray]:
    """March ``u0`` for ``n_steps`` steps; return copies of the state at ``snapshot_steps``.

    Resuming: ``u0`` is the state after ``start_step`` steps and ``stored``
    the snapshots taken so far; the march then continues exactly as the
    uninterrupted one would have (same steps, same times, same arithmetic).
    ``checkpoint(n, u, snapshots)`` is offered the state after every step
    (it decides itself whether to write); on an interruption its
    ``write(n, u, snapshots)`` saves the last completed step.  ``scale``: max|u0| of the original
    initial state, for the growth limit (default: this u0's).  ``substeps``:
    how many of these steps make one ``time.dt`` (for the messages only).

    The state is checked after every step: a non-finite value, or an RMS past
    ``growth_limit × max(1, max|u0|)``, stops the run with a StabilityError that
    names the step, the time, the field and a smaller step to try.  A
    KeyboardInterrupt (Ctrl-C, or SIGTERM in the CLI) becomes
    :class:`~ssph_core.errors.Interrupted` carrying the snapshots stored so far.

    Parameters
    ----------
    rhs : callable
        ``rhs(t, u) -> du/dt``.
    u0 : numpy.ndarray
        The state to march from (copied).
    step : callable
        The integrator, ``step(rhs, t, u, dt) -> u_new``.
    dt : float
        The step.
    n_steps : int
        The last step number.
    snapshot_steps : numpy.ndarray
        Step numbers whose states are returned.
    fields : tuple of str
        Field names (first axis of the state), for the messages.
    integrator : str
        The integrator's name, for the messages.
    progress : callable, optional
        Called with the step number after every step.
    growth_limit : float
        Allowed growth of the RMS state over the initial scale.
    start_step : int
        Steps already done (``u0`` is the state after them).
    stored : list of numpy.ndarray, optional
        Snapshots taken before ``start_step``.
    checkpoint : Checkpoint, optional
        Offered the state after every step, see above.
    scale : float, optional
        max|u0| of the original initial state.
    substeps : int
        Steps per ``time.dt``.
    rows : callable, optional
        ``rows(u)``: the parts of a state that ``fields`` names, for the messages (default: its
        first axis; a flat moving state gives its fields and its motion, :func:`~.motion.rows_of`).

    Returns
    -------
    list of numpy.ndarray
        The states at ``snapshot_steps`` (those of ``stored`` first).

    Raises
    ------
    StabilityError
        At the first step whose state is non-finite or too large; ``last_state`` is the step before.
    Interrupted
        On KeyboardInterrupt, with ``states`` (the snapshots so far) and ``step`` (the last one's step);
        a ``checkpoint`` first saves the last completed step.
    """
    u = np.array(u0, dtype=float)
    flat = u.size
    # one pass per step: ‖u‖² is non-finite iff some entry is, and bounds every |u_i|
    if scale is None:
        scale = float(np.abs(u).max()) if flat else 1.0
    try:
        limit2 = (growth_limit * max(1.0, scale)) ** 2 * max(flat, 1)
    except OverflowError:          # |u0| beyond ~1e150: no finite bound; non-finite states still stop the run
        limit2 = float("inf")
    if stored is not None:
        out = list(stored)
    else:
        out = [u.copy()] if 0 in snapshot_steps else []
    wanted = set(int(s) for s in snapshot_steps)
    last = {"done": (start_step, u)}       # the last completed step, for a checkpoint on interruption
    try:
        with one_blas_thread():        # no BLAS worker left spinning on the cores the kernels use
            _march(rhs, u, step, dt, n_steps, wanted, out, fields, integrator, progress, limit2, start_step,
                   checkpoint, last, substeps, rows)
    except (KeyboardInterrupt, SystemError) as exc:
        # a signal that lands inside a threaded numba kernel surfaces as a SystemError caused by it
        if isinstance(exc, SystemError) and not isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
            raise
        n_last, u_last = last["done"]
        if checkpoint is not None and n_last > start_step:
            taken = sum(1 for w in wanted if w <= n_last)   # snapshots up to that step, exactly
            checkpoint.write(n_last, u_last, out[:taken])
        done = len(out)
        raise Interrupted(f"interrupted after {done} of {len(wanted)} snapshots", states=out,
                          step=int(sorted(wanted)[done - 1]) if done else 0) from None
    return out


def _march(rhs, u, step, dt, n_steps, wanted, out, fields, integrator, progress, limit2, start=0,
           checkpoint=None, last=None, substeps=1, rows=None):
    """The step loop of :func:`integrate`: appends snapshots to ``out`` and checks the growth limit."""
    t = start * dt
    for n in range(start + 1, n_steps + 1):
        previous = u               # steps return new arrays: the last accepted state stays intact
        u = step(rhs, t, u, dt)
        t = n * dt
        v = u.reshape(-1)
        if not float(np.einsum("i,i->", v, v)) <= limit2:    # not BLAS: its spinning threads slow the kernels
            per_field = [np.abs(part).max() for part in (u if rows is None else rows(u))]
            bad = int(np.argmax(np.nan_to_num(per_field, nan=np.inf)))
            peak = per_field[bad]
            what = "became non-finite" if not np.isfinite(peak) else f"grew to max |{fields[bad]}| = {peak:.3g}"
            scene_dt = dt * substeps
            how = f" in {substeps} substeps of {dt:g}" if substeps > 1 else ""
            raise StabilityError(
                f"time integration became unstable at step {n} of {n_steps} (t = {t:.6g}): field "
                f"{fields[bad]!r} {what} with time.dt = {scene_dt:g}{how} and the {integrator or 'chosen'} "
                f"integrator (try time.dt = {scene_dt / 2:g}, or time.dt = 'auto')", step=n, time=t,
                last_state=previous)
        if n in wanted:
            out.append(u.copy())
        if last is not None:
            last["done"] = (n, u)          # one store: never a step paired with another step's state
        if checkpoint is not None:
            checkpoint(n, u, out)
        if progress is not None:
            progress(n)
