"""One state marched through a run: the time grid, stable steps, substeps, splitting, checkpoints.

The solver (:mod:`ssph_core.methods.solvers`) owns a :class:`RunState` per
run and passes it here; the :class:`~.problem.Problem` stays what the scene
defined.  :func:`march` integrates one state (PC coefficients or a batch of
samples, Alg. 3) with the scene's integrator, split into diffusion and the
rest where the scene asks (Strang), substepped where the diffusion limit
needs it; a blow-up is reported with the spectrum's verdict
(:func:`with_prediction`), which never suggests a step at or above the one
that failed.  An initial state that is not finite is refused before the first
step (:func:`check_finite`), naming the ``initial.<field>`` key and where, and
so is a diffusion term whose diffusivity can be negative
(:meth:`~.algebra.Algebra.check_diffusion`).
"""
from __future__ import annotations

import functools
import re
import time
from dataclasses import dataclass

import numpy as np

from ..errors import Interrupted, SceneError, SSPHError, StabilityError
from . import filters, motion
from .integrate import Progress, integrate, strang_split, time_grid
from .problem import Problem
from .rhs import build_rhs, splits

#: ``time.dt = "auto"`` takes this fraction of the largest stable step the spectrum predicts.
AUTO_SAFETY = 0.8
#: ``time.substeps = "auto"`` keeps each substep below this fraction of the diffusion limit.
SUBSTEP_SAFETY = 0.9
#: ``time.substeps = "auto"`` refuses to split one step into more substeps than this.
MAX_SUBSTEPS = 10**6


@dataclass
class RunState:
    """What a run decides as it goes (owned by the solver; the problem stays immutable).

    Attributes
    ----------
    resolved_dt : float or None
        ``time.dt = "auto"`` once resolved from the spectrum.
    stability : dict or None
        The stability estimate behind ``resolved_dt`` (for metadata).
    stepping : dict or None
        The substeps or splitting chosen by the last :func:`march`.
    fixed_substeps : tuple or None
        ``(k, info)`` decided once for all batches of a Monte Carlo run.
    positions : list or None
        Moving particles (``particles.motion``): the positions (N, d, C) at each snapshot of
        the last :func:`march` (column 0 where the motion is shared), else None.
    crossing : list or None
        Moving particles: the crossing time (:func:`~.motion.crossing_time`) of every stage of the
        last :func:`march` that moved them.
    remesh : dict or None
        Moving particles with ``particles.remesh``: :meth:`~.motion.Remesher.describe` of the last march.
    """

    resolved_dt: float | None = None
    stability: dict | None = None
    stepping: dict | None = None
    fixed_substeps: tuple | None = None
    positions: list | None = None
    crossing: list | None = None
    remesh: dict | None = None


def grid(problem: Problem, state: RunState):
    """The run's time grid.

    Returns
    -------
    n_steps : int
    dt : float
    snapshots : ndarray of int
        The step numbers stored (times are ``snapshots * dt``).

    Raises
    ------
    SSPHError
        While ``time.dt = "auto"`` is not resolved yet.
    """
    tim = problem.scene.data["time"]
    dt = state.resolved_dt if state.resolved_dt is not None else tim["dt"]
    if dt == "auto":
        raise SSPHError("time.dt = 'auto' is resolved only once the initial state exists")
    return time_grid(dt, tim["t_end"], tim["snapshots"])


def resolve_dt(problem: Problem, algebra, u0: np.ndarray, state: RunState) -> None:
    """``time.dt = "auto"``: set ``state.resolved_dt`` to 0.8 × the largest stable step of the spectrum.

    Raises
    ------
    StabilityError
        When no step is stable (the linearised operator itself has growing modes).
    SceneError
        When ``u0`` is not finite (:func:`check_finite`), or a diffusion term's
        diffusivity can be negative (:meth:`~.algebra.Algebra.check_diffusion`).
    """
    if problem.scene.data["time"]["dt"] != "auto" or state.resolved_dt is not None:
        return
    check_finite(problem, algebra, u0)
    algebra.check_diffusion()
    from .stability import estimate, remedies
    est = estimate(problem, algebra, u0)
    if est["dt_max"] <= 0:
        raise StabilityError(f"time.dt = 'auto': no stable step exists for the {est['integrator']} integrator "
                             f"(largest Re λ = {est['max_real_part']:.3g}: the semi-discrete operator itself "
                             f"has growing modes, so no step, however small, keeps the growth over the run "
                             f"within {est['growth_allowed']:g}×); try {remedies(problem, algebra, shorter=True)}")
    state.resolved_dt = AUTO_SAFETY * est["dt_max"]
    state.stability = dict(est, dt_used=state.resolved_dt, safety=AUTO_SAFETY)


def substeps(problem: Problem, algebra, dt: float, state: RunState) -> tuple[int, dict | None]:
    """Steps per dt: ``time.substeps``, or for "auto" as many as the diffusion terms need.

    Returns
    -------
    k : int
        Substeps per step.
    info : dict or None
        Why (the diffusion limit), or None for one step.
    """
    setting = problem.scene.data["time"]["substeps"]
    if setting != "auto":
        return int(setting), None
    if state.fixed_substeps is not None:          # decided once for all of a Monte Carlo run's batches
        return state.fixed_substeps
    from .stability import diffusion_limit
    return substeps_for(problem, dt, diffusion_limit(problem, algebra))


def substeps_for(problem: Problem, dt: float, limit: dict | None) -> tuple[int, dict | None]:
    """Substeps of ``dt`` that keep below :data:`SUBSTEP_SAFETY` × a diffusion ``limit`` (or 1, None)."""
    if limit is None or dt <= SUBSTEP_SAFETY * limit["dt_max"]:
        return 1, None
    steps = dt / (SUBSTEP_SAFETY * limit["dt_max"]) if limit["dt_max"] > 0 else float("inf")
    if not steps <= MAX_SUBSTEPS:
        raise StabilityError(f"time.substeps = 'auto': the diffusion terms (|λ| ≤ {limit['rate']:.3g}) need a step "
                             f"of {limit['dt_max']:.3g}, more than {MAX_SUBSTEPS:g} substeps of time.dt = {dt:g}; "
                             f"lower the diffusivity or particles.n, or check the scene's parameters")
    k = int(np.ceil(steps))
    return k, dict(limit, substeps=k, dt_step=dt / k,
                   reason=f"time.dt = {dt:g} exceeds the diffusion limit {limit['dt_max']:.3g} of the "
                          f"{problem.scene.data['time']['integrator']} integrator (|λ| ≤ {limit['rate']:.3g}); "
                          f"{k} substeps of {dt / k:.3g}")


def diffusion_step(problem: Problem, dt: float) -> float:
    """The step the diffusion terms take before substepping: dt, or dt/2 in a Strang-split step."""
    return 0.5 * dt if splits(problem) else dt


def march(problem: Problem, algebra, u0: np.ndarray, state: RunState, progress: bool = False, label: str = "",
          checkpoint=None, resume: bool = False):
    """Integrate one state over the scene's time grid.

    The state is marched in substeps per dt where stability needs it
    (``state.stepping`` records it); ``checkpoint`` (a
    :class:`~ssph_core.engine.checkpoint.Checkpoint`) is written during the
    run and, with ``resume``, read first.

    Parameters
    ----------
    problem : Problem
    algebra : Algebra
        Galerkin (PC coefficients) or samples.
    u0 : ndarray, shape (fields, particles, columns)
        The initial state.
    state : RunState
        The run's decisions (``time.dt = "auto"`` must be resolved).
    progress : bool
        Show a progress bar labelled ``label``.

    Returns
    -------
    states : list of ndarray
        The snapshot states.
    times : ndarray
        Their times.
    dt : float
        The step used.
    solve_s : float
        Seconds of integration.

    Raises
    ------
    SceneError
        When ``u0`` is not finite (:func:`check_finite`), or a diffusion term's
        diffusivity can be negative (:meth:`~.algebra.Algebra.check_diffusion`), before any step.
    StabilityError
        On a blow-up, with the predicted stable step and the largest term (:func:`with_prediction`).
    Interrupted
        On SIGINT/SIGTERM, carrying the completed snapshots.
    """
    check_finite(problem, algebra, u0)
    algebra.check_diffusion()
    tim = problem.scene.data["time"]
    n_steps, dt, snaps = grid(problem, state)
    split = splits(problem)
    k, info = substeps(problem, algebra, 0.5 * dt if split else dt, state)
    watch = None                          # moving particles' diffusion substeps (motion.DiffusionSubsteps)
    shared = motion.MovedProblems() if problem.moves else None     # one cache for every part's stages
    if split:
        state.stepping = dict(info or {}, substeps=1, splitting="strang", diffusion_substeps=k,
                              reason=f"Strang splitting: the diffusion terms in {k} substep{'s' * (k > 1)} of "
                                     f"{dt / (2 * k):.3g} per half step, the rest once per dt = {dt:g}"
                                     + (f" (diffusion limit {info['dt_max']:.3g} of the {tim['integrator']} "
                                        f"integrator)" if info else ""))
        rhs = _rhs(problem, algebra, "rest", shared)
        count = k
        if problem.moves and motion.shared_motion(algebra) and tim["substeps"] == "auto":
            from .stability import diffusion_limit          # the limit follows the moving particles
            limit = diffusion_limit(problem, algebra)
            if limit is not None:
                count = watch = motion.DiffusionSubsteps(problem, algebra, shared, 0.5 * dt, limit, substeps_for)
        step = strang_split(problem.integrator, rhs, _rhs(problem, algebra, "diffusion", shared), count)
        k_march = 1
    else:
        state.stepping = info
        rhs, step, k_march = _rhs(problem, algebra, "all", shared), problem.integrator, k
    step = _with_filter(problem, algebra, step, dt / k_march)
    if problem.moves:                     # the crossing time at each step's first stage (motion.moving_rhs)
        step = _marking_step_starts(step, rhs)
    every = problem.scene.data["particles"]["remesh"]
    remesher = None
    if problem.moves and every:           # back onto the lattice every `every` steps (engine/remesh.py)
        remesher = motion.Remesher(problem, algebra, shared)
        step = motion.remeshing(step, remesher, every * k_march, dt / k_march)
    names, rows = problem.fields, None
    start, current, stored = 0, u0, None
    if problem.moves:                     # positions and volumes marched with the fields (engine.motion)
        current = motion.augment(problem, algebra, u0)
        names, rows = motion.state_names(problem, algebra), functools.partial(motion.rows_of, problem)
        if checkpoint is not None:
            checkpoint = MovingCheckpoint(checkpoint, problem, motion.shared_motion(algebra), watch)
    scale = float(np.abs(current).max()) if u0.size else 1.0      # of the initial state, also when resuming
    if checkpoint is not None:
        checkpoint.bind(dt, n_steps, k)
        found = checkpoint.load(k) if resume else None
        if found is not None:
            start, current, stored = found
    bar = Progress(label, n_steps * k_march, enabled=progress, first=start)
    t0 = time.perf_counter()
    try:
        states = integrate(rhs, current, step, dt / k_march, n_steps * k_march, snaps * k_march, names,
                           tim["integrator"], progress=bar, start_step=start, stored=stored,
                           checkpoint=checkpoint, scale=scale,
                           substeps=k_march, rows=rows)
    except StabilityError as exc:
        if problem.moves and exc.step is None:       # the motion's own verdict (engine.motion): no spectrum advice
            raise
        if problem.moves and exc.last_state is not None:
            exc = StabilityError(str(exc), step=exc.step, time=exc.time,
                                 last_state=motion.fields_of(problem, exc.last_state))
        raise with_prediction(exc, problem, algebra, u0, step=dt / k_march, dt=dt) from None
    except Interrupted as exc:
        exc.states = _fields_only(problem, state, exc.states)
        raise
    finally:
        bar.close()
    if problem.moves:
        state.crossing = list(rhs.crossing) or None
        state.remesh = None if remesher is None else remesher.describe()
    if watch is not None:
        state.stepping = dict(state.stepping or {}, **watch.describe())
    return _fields_only(problem, state, states), snaps * dt, dt, time.perf_counter() - t0


class MovingCheckpoint:
    """A checkpoint of a moving run: it keeps the state in rows, as it always has (:func:`~.motion.as_rows`), and
    gives back the marched layout (:func:`~.motion.as_flat`; a checkpoint written in rows before resumes too).

    With ``watch`` (the run's :class:`~.motion.DiffusionSubsteps`) its estimate as of the step written goes
    with the state, so that a resumed run takes the substeps the uninterrupted one takes.
    """

    def __init__(self, checkpoint, problem: Problem, shared: bool, watch=None):
        self.checkpoint, self.problem, self.shared, self.watch = checkpoint, problem, shared, watch
        self._watched = None           # the watch's mark after the last completed step

    def bind(self, dt: float, n_steps: int, substeps: int) -> None:
        """As :meth:`Checkpoint.bind <ssph_core.engine.checkpoint.Checkpoint.bind>`."""
        self.checkpoint.bind(dt, n_steps, substeps)

    def load(self, substeps: int):
        """As :meth:`Checkpoint.load <ssph_core.engine.checkpoint.Checkpoint.load>`, the state in the marched layout."""
        found = self.checkpoint.load(substeps)
        if found is None:
            return None
        step, state, snaps = found
        if self.watch is not None and self.checkpoint.extra:
            self.watch.restore(self.checkpoint.extra)
        return step, motion.as_flat(self.problem, state, self.shared), \
            [motion.as_flat(self.problem, s, self.shared) for s in snaps]

    def __call__(self, n: int, u: np.ndarray, snapshots: list) -> None:
        """Offered after every step: written (in rows) when due."""
        if self.watch is not None:
            self._watched = self.watch.mark()
        if self.checkpoint.due(n):            # converted only when written
            self.write(n, u, snapshots)
            self.checkpoint.written_at()

    def write(self, n: int, u: np.ndarray, snapshots: list) -> None:
        """The state after step n and the snapshots so far, in rows (and the watch's estimate after step n)."""
        self.checkpoint.write(n, motion.as_rows(self.problem, u), [motion.as_rows(self.problem, s) for s in snapshots],
                              None if self._watched is None else self.watch.state(self._watched))


def _marking_step_starts(step, rhs):
    """``step`` that first tells a moving ``rhs`` a step starts (:func:`~.motion.moving_rhs`'s ``step_starts``)."""
    def stepped(f, t, u, h):
        rhs.step_starts()
        return step(f, t, u, h)
    return stepped


def _rhs(problem: Problem, algebra, part: str, shared=None):
    """The right-hand side of one part of the terms: on fixed particles, or moving them (:mod:`.motion`)."""
    return motion.moving_rhs(problem, algebra, part, shared) if problem.moves else build_rhs(problem, algebra, part)


def _fields_only(problem: Problem, state: RunState, states: list) -> list:
    """The fields of moving snapshot states; their positions go to ``state.positions``."""
    if not problem.moves or states is None:
        state.positions = None
        return states
    parts = [motion.split(problem, s) for s in states]
    state.positions = [x for _, x in parts]
    return [u for u, _ in parts]


def _with_filter(problem: Problem, algebra, step, dt: float):
    """The step followed by the scene's coefficient filter (:mod:`.filters`) in the Galerkin algebra."""
    cfg = problem.scene.data["stochastic"]["filter"]
    basis = getattr(algebra, "basis", None)
    if basis is None:
        return step
    sigma = filters.factors(cfg["kind"], cfg["strength"], cfg["order"], basis.indices, dt)
    # moving particles: the positions and volumes after the fields are not PC coefficients
    return step if sigma is None else filters.filtered(
        step, sigma, functools.partial(motion.fields_of, problem) if problem.moves else None)


def check_finite(problem: Problem, algebra, u0: np.ndarray) -> None:
    """Refuse an initial state with a non-finite value (inf or nan), naming the key and where.

    Parameters
    ----------
    problem : Problem
    algebra : Algebra
        The algebra ``u0`` is in: a sampling one (``xi``, one sample per column)
        or the Galerkin one (PC coefficients per column).
    u0 : ndarray, shape (fields, particles, columns)

    Raises
    ------
    SceneError
        Naming ``initial.<field>`` (or the random field's ``mean`` key), the
        particle and its position, and the sample (with its germ values) or
        the PC coefficient.
    """
    finite = np.isfinite(u0)
    if finite.all():
        return
    f, n, c = (int(i) for i in np.argwhere(~finite)[0])
    field = problem.fields[f]
    expr = problem.initial_exprs[field]
    key, text = f"initial.{field}", expr.text
    if text.strip() in problem.field_names:          # a KL field's mean is what can be non-finite
        key, text = f"stochastic.fields.{text.strip()}.mean", problem.scene.data["stochastic"]["fields"][
            text.strip()]["mean"]
    x = problem.particles.x[n].round(4).tolist()
    xi = getattr(algebra, "xi", None)
    if xi is not None:
        germs = ", ".join(f"{g.name} = {float(g.to_value(xi[c:c + 1, d])[0]):.4g}"
                          for d, g in enumerate(problem.germs[:4])) + (", ..." if len(problem.germs) > 4 else "")
        column = f", sample {c}" + (f" ({germs})" if germs else "")
    else:
        column = f", PC coefficient {c}" if u0.shape[2] > 1 else ""
    raise SceneError(f"{key} = {text!r} is not finite ({u0[f, n, c]}) at particle {n} (x = {x}){column}; "
                     f"change it so that it is finite everywhere")


#: The integrator's own advice at the end of a blow-up message, replaced where the spectrum says more.
_STEP_ADVICE = re.compile(r" \(try time\.dt = [^,()]*, or time\.dt = 'auto'\)$")


#: Above this many unknowns (particles × fields × columns) a blow-up is reported without the spectrum's advice.
PREDICTION_UNKNOWNS = 200_000


def with_prediction(exc: StabilityError, problem: Problem, algebra, u0, step: float | None = None,
                    dt: float | None = None) -> StabilityError:
    """Add the spectrum's verdict to a blow-up: the predicted limit, what kind of mode is fastest, what to try.

    The advice never suggests a step at or above the one that failed: where the
    limit predicted at t = 0 is at or above it, the message says that the
    linearised prediction does not explain the blow-up (a nonlinear
    instability) and suggests half the step, a stabilisation or a lower order
    instead; where the linearised operator itself has growing modes, that no
    step helps.

    Parameters
    ----------
    exc : StabilityError
        The integrator's error.
    problem : Problem
    algebra : Algebra
    u0 : ndarray
        The initial state (the spectrum is taken there).
    step : float, optional
        The integrator's step that failed (``time.dt`` over its substeps); default ``dt``.
    dt : float, optional
        The scene's ``time.dt`` of the run; default the scene's, where it is a number.

    Returns
    -------
    StabilityError
        With the same step, time and last state; ``exc`` itself where the spectrum cannot be computed, or
        where the state has more than :data:`PREDICTION_UNKNOWNS` unknowns (a large batch of samples).
    """
    from .stability import estimate, remedies
    if np.asarray(u0).size > PREDICTION_UNKNOWNS:
        # ARPACK on a large batch of samples takes longer than the run: no advice rather than a hang
        return exc
    try:
        est = estimate(problem, algebra, u0)
    except Exception:        # the estimate is advice; the blow-up itself is the error
        return exc
    if dt is None:
        scene_dt = problem.scene.data["time"]["dt"]
        dt = float(scene_dt) if isinstance(scene_dt, (int, float)) else None
    step = dt if step is None else step
    lam = complex(*est["largest_eigenvalue"])
    kind = "oscillatory (advective terms)" if abs(lam.imag) >= abs(lam.real) else "damped (diffusive terms)"
    grew = largest_term(problem, algebra, exc.last_state)
    dt_max, integrator = est["dt_max"], est["integrator"]
    base = _STEP_ADVICE.sub("", str(exc))
    if dt_max <= 0:
        message = (f"{base}. {grew}The linearised operator at t = 0 itself has growing modes (largest Re λ = "
                   f"{est['max_real_part']:.3g}): no step, however small, keeps their growth over the run within "
                   f"{est['growth_allowed']:g}×, so neither a smaller time.dt nor time.dt = 'auto' helps; try "
                   f"{remedies(problem, algebra, shorter=True)}")
    elif step is None or dt_max < step:
        message = (f"{exc}. {grew}The spectrum predicts a stable limit dt ≤ {dt_max:.3g} for the "
                   f"{integrator} integrator (the fastest mode is {kind}, |λ| = {abs(lam):.3g}); "
                   f"set time.dt = {AUTO_SAFETY * dt_max:.3g} or time.dt = 'auto'")
    else:
        examples = ("a shock steepening, as in Burgers, or Gibbs oscillations of the truncated chaos in the random "
                    "space" if getattr(algebra, "basis", None) is not None else "a shock steepening, as in Burgers")
        message = (f"{base}. {grew}The spectrum at t = 0 predicts a stable limit dt ≤ {dt_max:.3g} for the "
                   f"{integrator} integrator (the fastest mode is {kind}, |λ| = {abs(lam):.3g}), at or above the "
                   f"step that failed ({step:.3g}): the linearised prediction does not explain this blow-up, a "
                   f"nonlinear instability that grew during the run ({examples}); a larger step or time.dt = "
                   f"'auto' would not help. Try {remedies(problem, algebra, dt)}")
    return StabilityError(message, step=exc.step, time=exc.time, last_state=exc.last_state)


def largest_term(problem: Problem, algebra, state) -> str:
    """Which declared term dominated the right-hand side at the last finite state (a sentence, or '')."""
    if state is None or not np.all(np.isfinite(state)):
        return ""
    best, size = None, -1.0
    for f, terms in problem.terms.items():
        for term in terms:
            only = {g: ((term,) if g == f else ()) for g in problem.terms}
            value = float(np.abs(build_rhs(problem, algebra, terms=only)(0.0, state)).max())
            if value > size:
                best, size = f"{f}: {term}", value
    return f"The largest term at the last finite step was {best} (max {size:.3g}). " if best else ""
