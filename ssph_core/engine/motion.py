"""Moving particles (paper Alg. 3, lines 13, 15 and 22) in the arbitrary Lagrangian–Eulerian form.

Algorithm 3 moves the particles with the mean velocity, ``x̃_j = x_j + Δt û_j0``
(predictor, line 13), rebuilds the neighbours at the predicted positions
(line 15) and corrects ``x_j ← x_j + Δt/2 (û_j0ⁿ + û_j0ⁿ⁺¹)`` (line 22), but
evaluates the same right-hand side.  Along a path moving with a velocity w the
time derivative is ``du/dt = ∂u/∂t + w·∇u``, so taken literally that changes
the PDE.  The consistent form, built here, adds ``w·∇f`` to every field's
right-hand side::

    d f_j/dt = R_f(u; x) + w_j · (∇f)_j,     d x_j/dt = w_j,     d ln V_j/dt = (∇·w)_j

with the operator's declared transport velocity (:attr:`Operator.velocity
<ssph_core.contract.terms.Operator.velocity>`): its mean in the Galerkin
algebra (the particles of an S-SPH run are deterministic), each sample's own in
a sampling one (plain Lagrangian SPH per sample).  The volumes ``V = m/ρ``
follow the continuity equation, so a particle keeps its mass; their logarithm is
marched, so they stay positive whatever the step.  ``w = 0`` is the
fixed-particle scheme exactly; for 1-D Burgers at order 0 the two gradient
terms cancel and every particle keeps its value along its characteristic.

An optional particle-shifting velocity (``particles.shifting``, :func:`shift_velocity`)
keeps the particles regular where the flow compresses and expands them; the ALE
term accounts for it, so the PDE solved does not change.

The state the integrator marches is the fields followed by the d coordinates
and the log-volumes.  Where the motion is shared (Galerkin) it is one flat array,
the fields' ``F·N·C`` values then ``(N, d + 1)`` positions and log-volumes
(:func:`augment`, :func:`fields_of`, :func:`motion_of`): each Heun update and
right-hand side moves ``(d + 1)·N`` values more than the fixed run's, not a row
of ``N·C`` (with 56 PC coefficients the row made every update half as long
again).  Checkpoints keep the rows ``(F + 1, N, C)`` (positions in columns 0 … d
of the last row) or ``(F + d + 1, N, C)`` (in column 0, fewer columns than d + 1),
and those written before the flat layout resume too (:func:`as_rows`,
:func:`as_flat`).  Where each column moves on its own (samples) the state is
``(F + d + 1, N, C)``, every column with its own positions.  Every stage of every integrator
(Heun's predictor and corrector as Alg. 3; SSP-RK3, RK4 the same way) rebuilds
the neighbours, ghosts and SPH operators at its own positions
(:meth:`~.problem.Problem.moved`); a fixed-particle scene builds none of this.
"""
from __future__ import annotations

import numba
import numpy as np

from ..contract.terms import Derivative
from ..errors import SceneError, StabilityError
from ..particles.neighbors import box_tree, wrap_into_box
from ..particles.walls import WallOperator
from .problem import Problem
from .remesh import RemeshOperator
from .rhs import build_rhs

#: Particle-columns up to which every column of a sampling run (each sample moves on its own) keeps its
#: candidate neighbours (:mod:`~ssph_core.particles.verlet`, ~500 bytes a particle each: ~1 GB); a larger
#: batch builds each column's operators from scratch.
STENCIL_BUDGET = 2_000_000

#: Names of the extra state rows, after the fields, in the messages of a blow-up.
POSITION_NAMES = ("x-position", "y-position", "z-position")


def shared_motion(algebra) -> bool:
    """Whether every column moves with one velocity (Galerkin: the mean) rather than one per column."""
    return algebra.transport(np.zeros((1, algebra.columns))).shape[1] == 1


def augment(problem: Problem, algebra, u0: np.ndarray) -> np.ndarray:
    """The moving state: ``u0`` followed by the initial positions and log-volumes.

    Parameters
    ----------
    problem : Problem
    algebra : Algebra
    u0 : ndarray, shape (F, N, C)

    Returns
    -------
    ndarray
        Flat, ``F·N·C + (d + 1)·N`` values, where the motion is shared; else ``(F + d + 1, N, C)``.
    """
    rows = np.concatenate([problem.particles.x.T, np.log(problem.particles.volume)[None, :]])     # (d + 1, N)
    u0 = np.asarray(u0, float)
    if shared_motion(algebra):
        return np.concatenate([u0.reshape(-1), rows.T.reshape(-1)])
    return np.concatenate([u0, np.broadcast_to(rows[:, :, None], rows.shape + (u0.shape[2],))])


def fields_of(problem: Problem, state: np.ndarray) -> np.ndarray:
    """A moving state's fields, ``(F, N, C)`` (a view)."""
    nf = len(problem.fields)
    if state.ndim == 1:
        n = problem.particles.n
        size = state.size - (problem.scene.dim + 1) * n
        return state[:size].reshape(nf, n, size // (nf * n))
    return state[:nf]


def motion_of(problem: Problem, state: np.ndarray) -> np.ndarray:
    """A flat moving state's positions and log-volumes, ``(N, d + 1)`` (a view)."""
    n, d = problem.particles.n, problem.scene.dim
    return state[state.size - (d + 1) * n:].reshape(n, d + 1)


def shared_positions(problem: Problem, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The shared motion's positions (N, d) and volumes (N,) in a flat moving state."""
    rows = motion_of(problem, state)
    with np.errstate(over="ignore"):        # a log-volume that blew up is reported by moving_rhs's stage()
        return rows[:, :-1], np.exp(rows[:, -1])


def rows_of(problem: Problem, state: np.ndarray) -> list:
    """A moving state's parts by :func:`state_names` (the fields, then the motion), for a blow-up's message."""
    if state.ndim == 1:
        return list(fields_of(problem, state)) + [motion_of(problem, state)]
    return list(state)


def as_rows(problem: Problem, state: np.ndarray) -> np.ndarray:
    """A flat moving state in rows, as checkpoints keep it: ``(F + 1, N, C)`` with the positions and log-volume in
    columns 0 … d of the last row, or ``(F + d + 1, N, C)`` in column 0 where there are fewer columns.  Others as they are."""
    if state.ndim != 1:
        return state
    u, rows = fields_of(problem, state), motion_of(problem, state)
    n, c, d = u.shape[1], u.shape[2], problem.scene.dim
    if c >= d + 1:
        extra = np.zeros((1, n, c))
        extra[0, :, :d + 1] = rows
    else:
        extra = np.zeros((d + 1, n, c))
        extra[:, :, 0] = rows.T
    return np.concatenate([u, extra])


def as_flat(problem: Problem, state: np.ndarray, shared: bool) -> np.ndarray:
    """The marched layout of a state in rows (:func:`as_rows`, or a checkpoint written before the flat layout)."""
    if not shared or state.ndim == 1:
        return state
    nf, d = len(problem.fields), problem.scene.dim
    rows = state[nf, :, :d + 1] if state.shape[0] == nf + 1 else state[nf:nf + d + 1, :, 0].T
    return np.concatenate([state[:nf].reshape(-1), np.ascontiguousarray(rows).reshape(-1)])


def state_names(problem: Problem, algebra) -> tuple:
    """The names of a moving state's parts (:func:`rows_of`), for the messages of a blow-up."""
    if shared_motion(algebra):
        return tuple(problem.fields) + ("positions and log-volume",)
    return tuple(problem.fields) + POSITION_NAMES[:problem.scene.dim] + ("log-volume",)


def split(problem: Problem, state: np.ndarray):
    """A moving state's fields ``(F, N, C)`` and its positions ``(N, d, C)`` (wrapped into periodic boxes; one
    column where the motion is shared)."""
    f, d = len(problem.fields), problem.scene.dim
    p = problem.particles
    if state.ndim == 1:
        x = wrap_into_box(motion_of(problem, state)[:, :d], p.lower, p.upper, p.periodic)[:, :, None]
        return fields_of(problem, state), x
    x = wrap_into_box(state[f:f + d].transpose(1, 2, 0), p.lower, p.upper, p.periodic)     # (N, C, d)
    return state[:f], x.transpose(0, 2, 1)


class MovedProblems:
    """The last moved problems and algebras, by position: stages at the same positions build once.

    A Strang-split step's diffusion half steps do not move the particles, and the first
    stage of the advection step is at the positions the first half step ended at; one
    cache shared by the parts' right-hand sides builds each set of operators once.
    """

    def __init__(self, keep: int = 2):
        self.keep, self.entries = keep, []
        self.pinned_key, self.pinned = None, None

    def pin(self, x: np.ndarray, volume: np.ndarray) -> None:
        """Keep the shared motion's problem at ``x`` and ``volume`` once built, never released (a remeshed run's
        lattice, :mod:`.remesh`: every step after a remesh starts there)."""
        self.pinned_key = (None, x.tobytes(), volume.tobytes())

    def get(self, problem: Problem, algebra, x: np.ndarray, volume: np.ndarray, column):
        """``(moved problem, moved algebra)`` at ``x`` and ``volume`` (for ``column``, where each moves alone)."""
        key = (column, x.tobytes(), volume.tobytes())
        pinned = key == self.pinned_key
        if pinned and self.pinned is not None:
            return self.pinned
        for k, value in self.entries:
            if k == key:
                return value
        track = ("motion", column)
        if column is not None and algebra.columns * problem.particles.n > STENCIL_BUDGET:
            track = None              # a sampling batch too large for one kept neighbour list per column
        moved = problem.moved(x, volume, track=track)
        value = (moved, algebra.moved(moved) if column is None else algebra.moved(moved, column))
        if pinned:                    # kept apart from the entries: never released
            self.pinned = value
            return value
        for _, (old, old_algebra) in self.entries[self.keep - 1:]:      # no stage uses them again
            release(old, old_algebra)
        self.entries = [(key, value)] + self.entries[:self.keep - 1]
        return value


def release(moved: Problem, algebra) -> None:
    """Drop what a moved problem and its algebra built at their positions (operators, couplings, data).

    The problems of past stages are referenced from cycles (a problem's coefficients refer back
    to it), which the cyclic collector frees late: with crowded particles (a few hundred
    neighbours each) the operators of the dozens of stages it held filled 24 GB at 128².
    """
    moved.operators.release()
    if hasattr(algebra, "release"):         # the Galerkin algebra's couplings (samples keep nothing of the sort)
        algebra.release()


def shift_velocity(moved: Problem, w: list, strength: float) -> list:
    """The particle-shifting velocity ``w_s = −A h max|w| ∇C`` (Fickian shifting, Lind et al. 2012), per axis (N, 1).

    ``C_i = V̄ Σ_j W_ij`` is the particle concentration (1 on a regular
    distribution; ``V̄`` the mean volume: the particles' own volumes follow the
    compression and would hide it) and ``∇C_i = V̄ Σ_j ∇_i W_ij`` over the real and ghost neighbours,
    so particles drift from crowded to sparse regions; with the ALE term the shift
    needs no separate correction of the fields.  ``A`` is ``particles.shifting``;
    ``max|w|`` the largest transport speed (a velocity scale, so the shift is one
    too), at least 1e-12.
    """
    sums = moved.operators.kernel_gradient_sums()
    h = moved.particles.h if moved.particles.h_local is None else moved.particles.h_local[:, None]
    scale = -strength * h * max(max(float(np.abs(wa).max()) for wa in w), 1e-12) * float(np.mean(moved.particles.volume))
    return [scale * sums[:, a:a + 1] for a in range(moved.scene.dim)]


def spacing(problem: Problem, x: np.ndarray) -> tuple[float, float]:
    """The smallest and largest nearest-neighbour distance of particles at ``x`` (N, d), periodic axes wrapped."""
    p = problem.particles
    tree, shifted = box_tree(x, p.lower, p.upper, p.periodic)
    d, _ = tree.query(shifted, k=2)
    return float(d[:, 1].min()), float(d[:, 1].max())


def describe(problem: Problem, positions: list, crossing: list | None = None, dt: float | None = None) -> dict:
    """What a moving Galerkin run did with its particles, for ``meta["motion"]``.

    Parameters
    ----------
    problem : Problem
    positions : list of ndarray, shape (N, d, C)
        The snapshot positions (column 0: the shared motion).
    crossing : list of float, optional
        :func:`crossing_time` at the first stage of every step of the run.
    dt : float, optional
        The step, to compare with the smallest crossing time.

    Returns
    -------
    dict
        The settings and, per snapshot, the smallest and largest particle spacing (the lattice's is ``dx``).
    """
    part = problem.scene.data["particles"]
    gaps = [spacing(problem, x[:, :, 0]) for x in positions]
    extra = {}
    if crossing:
        extra["crossing_time_min"] = float(min(crossing))
        if dt is not None:
            extra["steps_to_crossing_min"] = float(min(crossing) / dt)
    return {**extra, "kind": part["motion"], "velocity": list(problem.operator.velocity[:problem.scene.dim]),
            "h": part["h"], "shifting": part["shifting"], "spacing_min": [g[0] for g in gaps],
            "spacing_max": [g[1] for g in gaps],
            "form": "ALE: w·∇f added to every field, volumes by continuity (engine/motion.py)"}


def moving_rhs(problem: Problem, algebra, part: str = "all", cache: MovedProblems | None = None):
    """``rhs(t, state)`` of a moving state (see the module docstring) for one part of the terms.

    Parameters
    ----------
    problem : Problem
        Its particles are the initial ones; each stage moves them.
    algebra : Algebra
    part : {"all", "diffusion", "rest"}
        As for :func:`~.rhs.build_rhs`.  The particles move, and ``w·∇f`` is added, in
        "all" and "rest"; the diffusion part of a split step acts at the current
        positions without moving them.
    cache : MovedProblems, optional
        Shared by the parts of a split step (default: one of its own).

    Returns
    -------
    callable
    """
    fields, dim = problem.fields, problem.scene.dim
    lower, upper = (np.asarray(b, np.float64) for b in (problem.particles.lower, problem.particles.upper))
    periodic = np.asarray(problem.particles.periodic, bool)
    nf = len(fields)
    moves = part != "diffusion"
    shared = shared_motion(algebra)
    velocity = tuple(problem.operator.velocity[:dim])
    problem.operators.record("motion:mean")
    cache = MovedProblems() if cache is None else cache
    shifting = float(problem.scene.data["particles"]["shifting"])
    crossing = []              # per step of a shared motion: how soon two neighbours would meet
    first = [True]             # the next stage is a step's first (rhs.step_starts(), called by the run's step)

    def stage(t, u, x, volume, column=None, into=None):
        """The fields' right-hand side at positions x (N, d) (written to ``into`` when given) and the rates of x and V."""
        k, outside = _first_bad_particle(np.ascontiguousarray(x, np.float64), np.ascontiguousarray(volume, np.float64),
                                         lower, upper, periodic)
        if k >= 0 and not outside:
            raise StabilityError(f"moving particles: particle {k} reached x = {x[k].tolist()}, volume "
                                 f"{volume[k]:.3g} at t = {t:.6g}; the motion is unstable (try a smaller "
                                 f"time.dt, or particles.motion = 'fixed')", time=t)
        if k >= 0:
            raise StabilityError(f"moving particles: particle {k} left the box through a wall at t = {t:.6g} "
                                 f"(x = {x[k].round(6).tolist()}, domain {lower.tolist()} … {upper.tolist()}); the "
                                 f"mean velocity carries it out (wall data with in- or outflow, too long a "
                                 f"time.dt, or fields that grew unstable): particles.motion = 'mean' needs a "
                                 f"velocity without flow through the walls; use particles.motion = 'fixed' or a "
                                 f"smaller time.dt", time=t)
        try:
            moved, alg = cache.get(problem, algebra, x, volume, column)
            seen = {} if moves else None        # the plain fields' first derivatives the terms compute
            out = build_rhs(moved, alg, part)(t, u, out=into, derivatives=seen)
        except SceneError as exc:          # e.g. a particle that lost its neighbours in an expansion
            which = "" if column is None else f" (column {column}: each sample moves with its own velocity)"
            raise StabilityError(f"moving particles at t = {t:.6g}{which}: {exc}. The motion spread or crowded "
                                 f"the particles beyond what h = {problem.particles.h:.3g} covers; try "
                                 f"particles.h = 'adaptive' (with a smaller time.dt), a larger particles.h_factor, "
                                 f"or particles.motion = 'fixed'", time=t) from None
        if not moves:
            return out, None, None
        ops = moved.operators
        grads = seen               # ∂_a f_k, (k, a): those of the terms (with their wall data), the rest below

        def grad(k, a):
            """∂_a of field k (walls: its ghosts' data included)."""
            if (k, a) not in grads:
                op = ops.fast_operator(Derivative((fields[k],), a))
                grads[k, a] = (op.apply(u[k], alg.boundary(fields[k], t)) if isinstance(op, WallOperator)
                               else op @ u[k])
            return grads[k, a]

        w, div = [], np.zeros((problem.particles.n, 1 if shared or column is not None else u.shape[2]))
        for a, declared in enumerate(velocity):
            sign, name = (-1.0, declared[1:]) if declared.startswith("-") else (1.0, declared)
            if name in fields:
                k = fields.index(name)
                w.append(sign * alg.transport(u[k]))
                div = div + sign * alg.transport(grad(k, a))
            else:
                arr = alg.coefficient_fn(name)(alg.one())
                w.append(sign * alg.transport(arr))
                # a coefficient has no wall condition: its ghosts carry it evenly (a constant has no divergence)
                div = div + sign * alg.transport(wall_derivative(ops, arr, a, odd_axis=None))
        if shifting > 0:                  # w += w_s (the ALE term below accounts for it: the PDE is unchanged)
            for a, wa in enumerate(shift_velocity(moved, w, shifting)):
                w[a] = w[a] + wa
                div = div + wall_derivative(ops, wa, a, odd_axis=a)     # no shift through a wall
        velocity_parts = tuple(np.ascontiguousarray(wa, np.float64) for wa in w)
        for k in range(nf):
            _add_transport(out[k], velocity_parts, tuple(np.ascontiguousarray(grad(k, a)) for a in range(dim)))
        if column is None and first[0]:   # the shared motion's step limit (meta["motion"] is the Galerkin run's)
            crossing.append(crossing_time(moved, w))
            first[0] = False
        return out, np.stack([wa[:, 0] if wa.shape[1] == 1 else wa for wa in w]), div

    def rhs(t, state):
        if state.ndim == 1:                     # the shared motion (see augment())
            u = fields_of(problem, state)
            out = np.empty(state.size)
            _, dx, div = stage(t, u, *shared_positions(problem, state), into=out[:u.size].reshape(u.shape))
            rates = motion_of(problem, out)
            if moves:
                rates[:, :dim] = dx.T
                rates[:, dim] = div[:, 0]
            else:
                rates[:] = 0.0
            return out
        if shared:
            raise ValueError(f"a shared motion's state is flat (motion.augment, motion.as_flat), not of shape "
                             f"{state.shape}")
        u = state[:nf]
        out = np.zeros(state.shape)             # samples: every column moves on its own
        with np.errstate(over="ignore"):
            volumes = np.exp(state[nf + dim])
        for c in range(state.shape[2]):
            x, volume = state[nf:nf + dim, :, c].T, volumes[:, c]
            out[:nf, :, c:c + 1], dx, div = stage(t, u[:, :, c:c + 1], x, volume, column=c)
            if moves:
                out[nf:nf + dim, :, c] = dx.reshape(dim, -1)
                out[nf + dim, :, c] = div[:, 0]
        return out

    def step_starts() -> None:
        """The next stage is the first of a step: its crossing time is recorded (once a step: 2.6 ms at 128²)."""
        first[0] = True

    rhs.crossing, rhs.step_starts = crossing, step_starts
    return rhs


def wall_derivative(ops, arr: np.ndarray, axis: int, odd_axis: int | None) -> np.ndarray:
    """``∂_axis`` of a velocity component over the real particles and ghosts that mirror it.

    A ghost carries the mirrored value with the sign of a reflection: odd across the
    walls normal to ``odd_axis`` (a vector's component there: no flow through the wall),
    even across the others (None: even everywhere, for a coefficient that has no wall
    condition).  Without walls, the plain operator.
    """
    op = ops.fast_operator(Derivative(("_",), axis))      # one matrix per axis, whatever the field
    if not isinstance(op, WallOperator):
        return op @ arr
    ghosts = ops.ghosts()
    parity = np.ones(ghosts.n)
    if odd_axis is not None:
        flipped = np.abs(ghosts.x[:, odd_axis] - ops.particles.x[ghosts.mirror, odd_axis]) > 0
        parity[flipped] = -1.0
    # D [u; S u + d] with S the odd extension's signs: d = (parity − sign) u_mirror gives parity · u_mirror
    return op.apply(arr, (parity - ghosts.sign)[:, None] * arr[ghosts.mirror])


def crossing_time(moved: Problem, w: list) -> float:
    """The shortest time in which two neighbouring real particles would meet at their current velocities.

    ``min r_ij / c_ij`` over the pairs closing in, ``c_ij = −(x_i − x_j)·(w_i − w_j) / r_ij``: a step
    longer than this lets particles pass each other (the Lagrangian step limit of the current particles;
    ``meta["motion"]`` reports its smallest value over the run against the step).  inf where none close in.
    """
    pairs = moved.operators.pairs()
    velocity = np.ascontiguousarray(np.stack([wa[:, 0] for wa in w], axis=1), np.float64)
    return float(_crossing_time(pairs.i, pairs.j, np.ascontiguousarray(pairs.dx), pairs.r, velocity,
                                moved.particles.n).min(initial=np.inf))


@numba.njit(cache=True, parallel=True)
def _crossing_time(i, j, dx, r, w, n):
    """:func:`crossing_time` over the pairs of real particles (``j < n``): the smallest per chunk of pairs."""
    chunks = 64
    best = np.full(chunks, np.inf)
    size = (i.size + chunks - 1) // chunks
    for c in numba.prange(chunks):
        for k in range(c * size, min(i.size, (c + 1) * size)):
            if j[k] >= n:
                continue
            closing = 0.0
            for a in range(w.shape[1]):
                closing -= dx[k, a] * (w[i[k], a] - w[j[k], a])
            closing /= r[k] if r[k] > 0 else 1.0
            if closing > 0:
                best[c] = min(best[c], r[k] / closing)
    return best


@numba.njit(cache=True)
def _first_bad_particle(x, volume, lower, upper, periodic):
    """The first particle whose position or volume is not finite or positive (and False), else the first
    one outside a wall of the box (and True); (-1, False) where every particle is fine.  One pass."""
    outside = -1
    for k in range(x.shape[0]):
        if not (np.isfinite(volume[k]) and volume[k] > 0):
            return k, False
        for a in range(x.shape[1]):
            if not np.isfinite(x[k, a]):
                return k, False
            if outside < 0 and not periodic[a] and (x[k, a] < lower[a] or x[k, a] > upper[a]):
                outside = k
    return outside, outside >= 0


@numba.njit(cache=True, parallel=True)
def _add_transport(out, w, grads):
    """``out += Σ_a w_a · ∂_a f`` in one pass (``w`` and ``grads`` tuples over the axes; each ``w_a`` of shape
    (N, 1) or (N, C), each gradient (N, C)), added axis by axis as separate passes would."""
    shared = w[0].shape[1] == 1
    for n in numba.prange(out.shape[0]):
        for c in range(out.shape[1]):
            s = out[n, c]
            for a in range(len(w)):
                s += (w[a][n, 0] if shared else w[a][n, c]) * grads[a][n, c]
            out[n, c] = s


class DiffusionSubsteps:
    """Diffusion substeps of a Strang-split moving run, from the current particles' Laplacian (the step limit
    recomputed as the particles move).

    At the start the run's substeps come from the initial particles' spectral radius ρ(L)
    (:func:`~.stability.diffusion_limit`).  Moving particles crowd and spread, and ρ(L) follows
    them: in ``burgers2d-random-viscosity`` at 128² it grew from 3.9e4 to 6.5e4 by t = 0.4 and the
    one substep chosen at t = 0 stopped being stable.  So before each step's diffusion half steps:

    * the Gershgorin bound ``G = max_i Σ_j |L_ij| ≥ ρ(L)`` of the current particles' Laplacian
      (:func:`~.stability.gershgorin_bound`, one pass over its values) gives substeps that are stable
      for certain; where they are no more than the last estimate's, they are taken (fewer where the
      particles spread);
    * else, within ``RECALIBRATE`` steps of the last estimate ρ_e (made where the bound was G_e), the
      estimate scaled as the bound has changed, ``CALIBRATION_MARGIN · ρ_e · G / G_e``, where its substeps
      are no more than the estimate's (the ratio G/ρ is the particles' arrangement, which a step changes
      little: 1.68 on the 128² lattice; ``burgers2d-random-viscosity`` sits at 0.63 of its one-substep
      limit with G at 1.05 of it, and estimated every step without this); not on the step after a
      remesh (``particles.remesh``), which changes the arrangement at once;
    * else ρ(L) is computed by ARPACK as at the start (tolerance 1e-3), warm-started from the last
      estimate's eigenvector with ``KRYLOV`` Krylov vectors (about 7 ms at 128², against 70 ms from a
      random start), and the substeps are those of ``SUBSTEP_SAFETY`` × its limit.

    The first step always takes the estimate.  ``burgers2d-fourier-ic`` at 128², whose particles stay
    near the lattice (G = 1.68 ρ there), then estimates on the first step alone.  The diffusivity bound is
    the initial one: the random fields at moved particles are convex combinations of the values it
    bounds (:meth:`~.problem.Problem.field_modes_at`).

    Parameters
    ----------
    problem : Problem
    algebra : Algebra
        The Galerkin algebra (one shared motion).
    cache : MovedProblems
        The split step's cache: the estimate's operators are those the half steps use.
    half_step : float
        The diffusion half step ``dt / 2``.
    limit : dict
        :func:`~.stability.diffusion_limit` of the initial particles.
    substeps_for : callable
        ``substeps_for(problem, dt, limit) -> (k, info)`` (:func:`~.run.substeps_for`).
    """

    KRYLOV = 8          # Krylov vectors of a warm-started estimate (a few ms at 128²; cold: ARPACK's default)
    CALIBRATION_MARGIN = 1.25    # the scaled estimate's allowance for the ratio G/ρ to drift
    RECALIBRATE = 25             # steps after which a scaled estimate is no longer trusted: ARPACK again

    def __init__(self, problem: Problem, algebra, cache: MovedProblems, half_step: float, limit: dict,
                 substeps_for):
        self.problem, self.algebra, self.cache = problem, algebra, cache
        self.half_step, self._substeps_for = half_step, substeps_for
        self.diffusivity = limit["largest_diffusivity"]
        self.vector = None                 # the last estimate's eigenvector (None: ARPACK's default start)
        self.history: list = []            # (t, ρ estimate or None where the bound sufficed, substeps, bound)
        self._estimated = None             # the substeps of the last ARPACK estimate
        from ..contract.terms import Laplacian
        self.factor = Laplacian(tuple(problem.fields[:1]))

    def _substeps(self, radius: float) -> int:
        from .stability import limit_at
        return max(1, self._substeps_for(self.problem, self.half_step, limit_at(self.problem, radius,
                                                                                self.diffusivity))[0])

    def __call__(self, t: float, state: np.ndarray) -> int:
        """The substeps for the step that starts at ``t`` from ``state``."""
        from .stability import gershgorin_bound, spectral_radius
        x, volume = shared_positions(self.problem, state)
        moved, _ = self.cache.get(self.problem, self.algebra, x, volume, None)
        op = moved.operators.fast_operator(self.factor)       # with walls: zero data, the folded operator
        mat = getattr(op, "interior", op)
        mat = getattr(mat, "matrix", mat)
        bound = gershgorin_bound(mat.indptr, mat.data)
        k = self._substeps(bound)
        if self._estimated is not None and k <= self._estimated:
            self.history.append((float(t), None, k, bound))
            return k
        last = next((i for i in range(len(self.history) - 1, -1, -1) if self.history[i][1] is not None), None)
        remeshed = remesh_number(t, 2.0 * self.half_step, self.problem.scene.data["particles"]["remesh"]) > 0
        if last is not None and len(self.history) - last < self.RECALIBRATE and not remeshed:   # (remeshed: estimate)
            _, rho_e, _, bound_e = self.history[last]
            if self._substeps(self.CALIBRATION_MARGIN * rho_e * bound / bound_e) <= self._estimated:
                self.history.append((float(t), None, self._estimated, bound))
                return self._estimated
        start = self.vector if self.vector is not None else \
            np.random.default_rng(0).standard_normal(self.problem.particles.n)
        rho, self.vector = spectral_radius(mat, start, self.KRYLOV if self.history else None)
        k = self._estimated = self._substeps(rho)
        self.history.append((float(t), rho, k, bound))
        return k

    def mark(self) -> tuple:
        """Where the watch is now, cheaply (the eigenvector is replaced by each estimate, never changed in place):
        :meth:`state` of it later gives what it is now."""
        return len(self.history), self._estimated, self.vector

    def state(self, mark: tuple | None = None) -> dict:
        """What the next step's decision depends on (for a checkpoint): the last estimate's substeps and
        eigenvector, and the history so far (as of ``mark``, default now)."""
        steps, estimated, vector = self.mark() if mark is None else mark
        history = np.array([(t, np.nan if rho is None else rho, k, bound)
                            for t, rho, k, bound in self.history[:steps]], float).reshape(-1, 4)
        return {"estimated": np.array(-1 if estimated is None else estimated),
                "vector": np.zeros(0) if vector is None else vector, "history": history}

    def restore(self, saved: dict) -> None:
        """Go on from :meth:`state` (a resumed run)."""
        k = int(saved["estimated"])
        self._estimated = None if k < 0 else k
        self.vector = None if saved["vector"].size == 0 else np.array(saved["vector"], float)
        self.history = [(float(t), None if np.isnan(rho) else float(rho), int(k), float(b))
                        for t, rho, k, b in saved["history"]]

    def describe(self) -> dict:
        """For ``meta["time_stepping"]``: the substeps' range over the run and the largest ρ(L) estimate."""
        ks = [h[2] for h in self.history] or [0]
        rhos = [h[1] for h in self.history if h[1] is not None] or [0.0]
        return {"diffusion_substeps_min": int(min(ks)), "diffusion_substeps_max": int(max(ks)),
                "laplacian_radius_max": float(max(rhos)),
                "laplacian_estimates": int(sum(h[1] is not None for h in self.history)),
                "diffusion_substeps_rule": "per step, from the Gershgorin bound of the current particles' "
                                           "Laplacian where its substeps are no more than the last estimate's, "
                                           "else from the last estimate scaled as the bound has changed (x 1.25, "
                                           "within 25 steps of it), else from its spectral radius (ARPACK, "
                                           "warm-started; engine/motion.py)"}


class Remesher:
    """Puts a moving state's particles back on the lattice (``particles.remesh``, :mod:`.remesh`); counts what it did.

    Parameters
    ----------
    problem : Problem
        The fixed-particle problem (its particles are the lattice).
    algebra : Algebra
    cache : MovedProblems
        The run's moved problems: the ghosts and wall data at the particles' positions come from there.
    """

    def __init__(self, problem: Problem, algebra, cache: MovedProblems):
        self.problem, self.algebra, self.cache = problem, algebra, cache
        dom = problem.scene.data["domain"]
        self.lattice = (problem.scene.data["particles"]["n"], dom["lower"], dom["upper"], dom["periodic"])
        self.cell = float(np.prod((np.asarray(dom["upper"], float) - np.asarray(dom["lower"], float))
                                  / np.asarray(self.lattice[0], float)))
        self.count = 0                      # remeshes since t = 0
        self.largest_shift = 0.0            # the largest distance a particle came back, since the run (re)started

    def _column(self, t: float, u: np.ndarray, x: np.ndarray, volume: np.ndarray, column) -> np.ndarray:
        """The fields ``u`` (F, N, C) of particles at ``x`` with ``volume`` on the lattice (:class:`RemeshOperator`)."""
        moved, alg = self.cache.get(self.problem, self.algebra, np.ascontiguousarray(x, np.float64),
                                    np.ascontiguousarray(volume, np.float64), column)
        ops, dim = moved.operators, self.problem.scene.dim
        ghosts = ops.ghosts()
        walled = ghosts is not None and ghosts.n > 0
        if walled:
            gvol = volume[ghosts.mirror] if ghosts.volume is None else ghosts.volume
            src, vol = np.concatenate([x, ghosts.x]), np.concatenate([volume, gvol])
            # a ghost's gradient is its mirror's reflected: ∇u_g = sign_g R ∇u_m (R flips the mirrored axes)
            flips = np.where(_mirrored_axes(moved, ghosts), -1.0, 1.0)
        else:
            src, vol = x, volume
        remesh = RemeshOperator(src, vol / self.cell, *self.lattice)
        out = np.empty_like(u)
        for k, field in enumerate(self.problem.fields):
            data = alg.boundary(field, t) if walled else None
            grads = []
            for a in range(dim):
                op = ops.fast_operator(Derivative((field,), a))
                grads.append(op.apply(u[k], data) if isinstance(op, WallOperator) else op @ u[k])
            out[k] = remesh.apply(u[k], grads, (ghosts.mirror, ghosts.sign, flips) if walled else None, data)
        gone = x - self.problem.particles.x
        box = np.asarray(self.lattice[2], float) - np.asarray(self.lattice[1], float)
        gone = np.where(np.asarray(self.lattice[3], bool), gone - box * np.round(gone / box), gone)   # periodic: nearest image
        self.largest_shift = max(self.largest_shift, float(np.sqrt(np.max(np.sum(gone * gone, axis=1)))))
        return out

    def __call__(self, t: float, state: np.ndarray, count: int) -> np.ndarray:
        """The state at time ``t`` with its particles on the lattice (a new array); ``count``: this remesh's number,
        counted from t = 0 (so that a resumed run reports what the uninterrupted one does)."""
        p = self.problem
        lattice_rows = np.concatenate([p.particles.x, np.log(p.particles.volume)[:, None]], axis=1)   # (N, d + 1)
        if state.ndim == 1:                   # the shared motion: one set of positions
            x, volume = shared_positions(p, state)
            new = state.copy()
            fields = fields_of(p, new)
            fields[:] = self._column(t, fields_of(p, state), x, volume, None)
            motion_of(p, new)[:] = lattice_rows
            if self.cache.pinned_key is None:     # the lattice's operators, kept: each step after a remesh starts there
                self.cache.pin(*(np.ascontiguousarray(a, np.float64) for a in shared_positions(p, new)))
        else:                                 # samples: every column moves on its own
            nf, d = len(p.fields), p.scene.dim
            new = state.copy()
            for c in range(state.shape[2]):
                x = np.ascontiguousarray(state[nf:nf + d, :, c].T)
                with np.errstate(over="ignore"):
                    volume = np.exp(state[nf + d, :, c])
                new[:nf, :, c:c + 1] = self._column(t, state[:nf, :, c:c + 1], x, volume, c)
            new[nf:, :, :] = lattice_rows.T[:, :, None]
        self.count = count
        return new

    def describe(self) -> dict:
        """For ``meta["motion"]``: how often the run remeshed and how far the particles had gone."""
        every = self.problem.scene.data["particles"]["remesh"]
        return {"remesh": every, "remeshes": self.count, "remesh_largest_return": self.largest_shift,
                "remesh_kernel": "M4' (Monaghan 1985), normalised and gradient-corrected, real particles and wall ghosts"}


def _mirrored_axes(moved: Problem, ghosts) -> np.ndarray:
    """Per ghost and axis, whether the ghost is its mirror's image across a wall normal to that axis, (G, d).

    Compared with the moved problem's (wrapped) positions: a mirror moved across a periodic face is not
    mirrored there; a mirror on a wall face is (its image there coincides with it).
    """
    xm = moved.particles.x[ghosts.mirror]
    walls = np.asarray(moved.wall_axes, bool)
    on_face = walls & ((xm == moved.particles.lower) | (xm == moved.particles.upper))
    return walls & ((np.abs(ghosts.x - xm) > 0) | on_face)


def remesh_number(t: float, dt: float, every: int) -> int:
    """Which remesh of ``particles.remesh = every`` ends at time ``t`` (the steps of ``dt`` counted from t = 0):
    1, 2, … after every ``every``-th step, 0 at any other time (and always for ``every = 0``)."""
    n = int(round(t / dt))
    return n // every if every and n > 0 and n % every == 0 else 0


def remeshing(step, remesher: Remesher, every: int, dt: float):
    """``step`` followed, after every ``every``-th step (counted from t = 0 by the step's time), by ``remesher``."""
    def stepped(rhs, t, u, h):
        out = step(rhs, t, u, h)
        count = remesh_number(t + h, dt, every)
        if count:
            out = remesher(t + h, out, count)
        return out
    return stepped
