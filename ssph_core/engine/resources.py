"""Resource guards: estimate memory and work before allocating, and refuse with the estimate, the limit
and the knob to turn.

Every estimate here is computed from the scene, the germs and the basis size
alone (``P = C(p + q, q)`` by :func:`~ssph_core.stochastic.basis.basis_size`,
quadrature node counts by :func:`~ssph_core.stochastic.basis.rule_points`), so
a run that cannot fit is refused before its first large array exists: the
particles (:func:`check_lattice`, called by
:class:`~ssph_core.engine.problem.Problem` before it lays them out), the
Galerkin state, matrices, triple tensor and projections
(:func:`check_galerkin`, :func:`check_triple`), the collocation grid
(:func:`check_collocation`) and the work of a run (:func:`check_work`).
"""
from __future__ import annotations

import math
import os

from ..errors import SSPHError
from ..memory import check_memory
from ..scene.loading import MAX_ORDER, time_steps
from ..stochastic.basis import MAX_GRID_NODES, basis_size, grid_text, rule_points

#: Most multiply-adds a run may need (set-up and integration), unless ``$SSPH_MAX_WORK`` says otherwise.
MAX_WORK = 10**16
#: Bytes per non-zero of the triple tensor while it is built (i, j, k, value, and their concatenation).
TRIPLE_BYTES = 64


def work_limit() -> float:
    """The most multiply-adds :func:`check_work` allows: ``$SSPH_MAX_WORK`` if set, else :data:`MAX_WORK`.

    Returns
    -------
    float

    Raises
    ------
    SSPHError
        When ``SSPH_MAX_WORK`` is set but not a positive number.
    """
    text = os.environ.get("SSPH_MAX_WORK", "").strip()
    if not text:
        return float(MAX_WORK)
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0:
        raise SSPHError(f"SSPH_MAX_WORK = {text!r}: expected a positive number of multiply-adds, e.g. 1e16")
    return value


def check_work(operations: float, what: str, knobs: str) -> None:
    """Raise SSPHError when a run's estimated ``operations`` (multiply-adds) exceed :func:`work_limit`.

    Parameters
    ----------
    operations : float
        Estimated multiply-adds.
    what : str
        What needs them, for the message.
    knobs : str
        The settings that lower them.

    Raises
    ------
    SSPHError
        With the estimate, the limit (``$SSPH_MAX_WORK`` raises it) and the knobs.
    """
    limit = work_limit()
    if operations > limit:
        raise SSPHError(f"{what} needs about {float(operations):.3g} multiply-adds, more than the limit of "
                        f"{limit:.3g} (days of computing; set SSPH_MAX_WORK to raise it); lower {knobs}")


def check_environment(environ=None) -> None:
    """Refuse settings of the environment that would fail later with a traceback.

    ``NUMBA_NUM_THREADS`` set to an integer below 1 makes ``import numba``
    raise; call this before numba is first imported.

    Parameters
    ----------
    environ : mapping, optional
        Default ``os.environ``.

    Raises
    ------
    SSPHError
        Naming the variable, its value and what to set.
    """
    environ = os.environ if environ is None else environ
    text = str(environ.get("NUMBA_NUM_THREADS", "")).strip()
    if not text:
        return
    try:
        threads = int(text)
    except ValueError:
        threads = None
    if threads is None or threads < 1:
        raise SSPHError(f"NUMBA_NUM_THREADS = {text!r}: must be a positive integer (the number of threads); "
                        f"set it to 1 or more, or unset it for one per core")


def state_bytes(fields: int, particles: int, columns: int, snapshots: int, temporaries: int = 10) -> int:
    """The state, its integrator temporaries and the stored snapshots, in bytes.

    Parameters
    ----------
    fields, particles, columns : int
        The state's shape.
    snapshots : int
        Snapshots stored.
    temporaries : int
        State-sized temporaries of the integrator.

    Returns
    -------
    int
        ``8 · fields · particles · columns · (snapshots + temporaries)``.
    """
    return 8 * fields * particles * columns * (snapshots + temporaries)


def regression_bytes(fields: int, particles: int, batch: int, samples: int, size: int, snapshots: int) -> int:
    """Peak bytes of a regression-chaos fit (:func:`ssph_core.methods.solvers.regression`).

    Parameters
    ----------
    fields, particles : int
        The state's fields and particles.
    batch, samples : int
        Samples run at once, and in all.
    size : int
        P, the basis size.
    snapshots : int
        Snapshots stored.

    Returns
    -------
    int
        A batch's state (:func:`state_bytes`); every sample's snapshots (M = fields · particles ·
        snapshots values each), three times: kept, copied by ``numpy.linalg.lstsq`` into its own
        Fortran-ordered right-hand side, and the residual ``design @ coef − values``; the fitted
        coefficients (P · M) and the design matrix with lstsq's copy of it.
    """
    m = fields * particles * snapshots
    return (state_bytes(fields, particles, min(batch, samples), snapshots) + 8 * m * (3 * samples + size + 2)
            + 16 * samples * size)


# ----------------------------------------------------------------------- particles
def lattice_neighbours(n_per_axis, lower, upper, h_factor: float, support: float) -> int:
    """Neighbours per particle of a lattice, bounded by the box around the kernel support.

    Parameters
    ----------
    n_per_axis : sequence of int
        Particles per axis.
    lower, upper : sequence of float
        The domain's corners.
    h_factor : float
        Smoothing length over the spacing of axis 0.
    support : float
        The kernel's support radius in units of h.

    Returns
    -------
    int
        ``Π_a min(n_a, 2 ⌈support · h / dx_a⌉ + 1)``.
    """
    spacing = [(hi - lo) / n for lo, hi, n in zip(lower, upper, n_per_axis)]
    radius = support * h_factor * spacing[0]
    return math.prod(min(int(n), 2 * math.ceil(radius / dx) + 1) for n, dx in zip(n_per_axis, spacing))


def lattice_bytes(n_per_axis, lower, upper, h_factor: float, support: float) -> int:
    """Bytes of a lattice of particles and of its neighbour pairs and SPH matrices.

    Parameters
    ----------
    n_per_axis, lower, upper, h_factor, support
        As for :func:`lattice_neighbours`.

    Returns
    -------
    int
        ``8 N (2d + 1)`` for the positions (the mesh, its stack, the volumes)
        and ``8 (6 + 2d)`` per neighbour pair (indices, displacements, distances,
        the tree's output and the d + 1 sparse matrices).
    """
    dim, n = len(n_per_axis), math.prod(int(v) for v in n_per_axis)
    pairs = n * lattice_neighbours(n_per_axis, lower, upper, h_factor, support)
    return 8 * n * (2 * dim + 1) + 8 * (6 + 2 * dim) * pairs


def check_lattice(scene, support: float) -> None:
    """Refuse a scene's particles before they are laid out when they and their neighbour pairs do not fit.

    Parameters
    ----------
    scene : Scene
        A validated scene (``particles.n``, ``domain``, ``particles.h_factor``).
    support : float
        The kernel's support radius in units of h.

    Raises
    ------
    SSPHError
        With the particle count, the estimate, the limit and ``particles.n`` to lower.
    """
    dom, part = scene.data["domain"], scene.data["particles"]
    n = math.prod(int(v) for v in part["n"])
    neighbours = lattice_neighbours(part["n"], dom["lower"], dom["upper"], part["h_factor"], support)
    check_memory(lattice_bytes(part["n"], dom["lower"], dom["upper"], part["h_factor"], support),
                 f"the lattice of {scene.name!r} (particles.n = {part['n']}: {n:,} particles, about "
                 f"{neighbours} neighbours each)", "particles.n (or particles.h_factor)")


# ------------------------------------------------------------------------ S-SPH
def set_size(problem, order: int) -> int:
    """P of the scene's index set at ``order``, without building the basis.

    Total degree (and adaptive, whose largest set it is) by
    :func:`~ssph_core.stochastic.basis.basis_size`; anisotropic and
    hyperbolic sets, subsets of it, by enumerating them.
    """
    p = len(problem.germs)
    if problem.scene.data["stochastic"]["index_set"] in ("anisotropic", "hyperbolic"):
        try:
            return int(problem.index_set(order).shape[0])
        except ValueError as exc:
            raise SSPHError(f"stochastic.index_set = {problem.scene.data['stochastic']['index_set']!r} at order "
                            f"{order}: {exc}; lower stochastic.order") from None
    return basis_size(p, order, _degrees(problem, order))


def _degrees(problem, order: int) -> list[int]:
    """The basis' highest degree per germ at ``order``: ``min(cap, order)``."""
    return [min(int(c), order) for c in problem.caps]


def projections(problem) -> list[tuple[str, tuple]]:
    """What an S-SPH run projects by tensor quadrature: (scene key, germs) of each expression and coefficient.

    Initial conditions (but not a bare KL field, whose coefficients are exact),
    Dirichlet data and forcing (``E[f Φ_l]``, Eq. 25–26) and random
    coefficients (``E[a Φ_i Φ_j]``, Alg. 4).

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    list of (str, tuple of int)
        The key for messages and the germ indices of its rule.
    """
    out = []
    for table, exprs in (("initial", problem.initial_exprs), ("boundary", problem.boundary_exprs),
                         ("forcing", problem.forcing_exprs)):
        for field, expr in exprs.items():
            if table == "initial" and expr.text.strip() in problem.field_names:
                continue
            dims = problem.dims_of(expr.names)
            if dims:
                out.append((f"{table}.{field}", dims))
    for name, c in problem.coefficients.items():
        if getattr(c, "kind", None) == "random" and getattr(c, "dims", ()):
            out.append((f"parameters.{name}", tuple(c.dims)))
    return out


def check_galerkin(problem, order: int, snapshots: int) -> int:
    """Refuse an S-SPH run before its basis is built; return the basis size P.

    Checks the order, then the state (with ``snapshots`` stored), the dense
    P × P Galerkin matrices and each tensor-quadrature projection's rule
    (nodes × (particles + P) values), from ``P = basis_size(...)`` and the
    rule sizes alone.

    Parameters
    ----------
    problem : Problem
    order : int
        Total degree q.
    snapshots : int
        Snapshots stored.

    Returns
    -------
    int
        P.

    Raises
    ------
    SSPHError
        For a negative or too high order, or an estimate above the memory limit (with the estimate,
        the limit and the knobs).
    """
    if not 0 <= order <= MAX_ORDER:
        raise SSPHError(f"order = {order}: the total degree must be in 0 … {MAX_ORDER}; "
                        f"give stochastic.order (or the order argument) in that range")
    name, p = problem.scene.name, len(problem.germs)
    f, n = len(problem.fields), problem.particles.n
    size = set_size(problem, order)
    matrices = 8 * size ** 2 * (p + 3 if problem.needs_product() else 3)
    check_memory(state_bytes(f, n, size, snapshots) + matrices,
                 f"S-SPH of {name!r} with {p} random inputs (germs) at order {order} (P = {size:,} basis functions)",
                 "stochastic.order (or stochastic.max_degree), the number of random inputs (KL modes), "
                 "time.snapshots or particles.n — or use Monte Carlo")
    degrees = _degrees(problem, order)
    for key, dims in projections(problem):
        points = rule_points([degrees[d] for d in dims], 32 if key.startswith("parameters.") else 8)
        nodes = math.prod(points)
        rows = 2 * size if key.startswith("parameters.") else n + size
        check_memory(8 * nodes * (rows + len(dims) + 2) + 8 * size ** 2,
                     f"S-SPH of {name!r}: projecting {key} over {len(dims)} germs on a tensor Gauss rule of "
                     f"{grid_text(points)} nodes (order {order}, P = {size:,})",
                     f"stochastic.order or the germs {key} depends on (KL modes, stochastic.max_degree), "
                     f"or make {key} linear in a KL field — or use Monte Carlo")
    return size


def check_triple(problem, basis, snapshots: int) -> None:
    """Refuse an S-SPH run whose triple tensor ``E[Φ_i Φ_j Φ_k]``, or whose work, is too large.

    The tensor's non-zeros are estimated by
    :meth:`~ssph_core.stochastic.basis.PolynomialBasis.triple_nonzeros`
    (only for terms that multiply two fields); the work is the tensor's
    set-up (``P³ · p``) and, for a fixed ``time.dt``, steps × substeps ×
    fields × particles × (non-zeros + P · neighbours), one right-hand side
    evaluation per step (a lower bound: Heun takes two, RK4 four).

    Parameters
    ----------
    problem : Problem
    basis : PolynomialBasis
    snapshots : int
        Snapshots stored.

    Raises
    ------
    SSPHError
        With the estimate, the limit and the knobs.
    """
    name, size = problem.scene.name, basis.size
    if problem.scene.data["stochastic"]["products"] == "quadrature":
        nodes = math.prod(problem.quadrature_points(basis.degree))
        if nodes > MAX_GRID_NODES:
            raise SSPHError(f"S-SPH of {name!r} with stochastic.products = 'quadrature': a tensor Gauss rule of "
                            f"{nodes:.3g} nodes over {basis.dim} germs exceeds the limit of {MAX_GRID_NODES:.3g}; "
                            f"use stochastic.products = 'galerkin', a lower order or fewer random inputs")
        f, n = len(problem.fields), problem.particles.n
        check_memory(state_bytes(f, n, nodes, 0, temporaries=24) + state_bytes(f, n, size, snapshots)
                     + 16 * nodes * size,
                     f"S-SPH of {name!r}: the right-hand side at {nodes:,} quadrature nodes (stochastic.products = "
                     f"'quadrature')", "stochastic.order or the number of random inputs, or stochastic.products = "
                                       "'galerkin'")
        return
    nnz = basis.triple_nonzeros() if problem.needs_product() else 0
    if nnz:
        check_memory(TRIPLE_BYTES * nnz + state_bytes(len(problem.fields), problem.particles.n, size, snapshots),
                     f"S-SPH of {name!r}: the triple tensor E[Φ_i Φ_j Φ_k] of P = {size:,} basis functions "
                     f"(about {nnz:.3g} non-zeros)",
                     "stochastic.order (or stochastic.max_degree) or the number of random inputs — or use Monte Carlo")
    tim = problem.scene.data["time"]
    work = size ** 3 * basis.dim if nnz else 0
    if tim["dt"] != "auto":
        dom, part = problem.scene.data["domain"], problem.scene.data["particles"]
        neighbours = lattice_neighbours(part["n"], dom["lower"], dom["upper"], part["h_factor"],
                                        problem.kernel.support)
        steps = time_steps(tim["dt"], tim["t_end"]) * (tim["substeps"] if tim["substeps"] != "auto" else 1)
        work += steps * len(problem.fields) * problem.particles.n * (nnz + size * neighbours)
    check_work(work, f"S-SPH of {name!r} with P = {size:,} basis functions",
               "stochastic.order, particles.n or time.t_end / time.dt — or use Monte Carlo")


# ------------------------------------------------------------------- collocation
def collocation_size(problem, level: int, sparse: bool) -> tuple[int, str]:
    """The node count of a collocation grid without building it, and its description.

    Tensor: ``Π_d (min(level, cap_d) + 1)``.  Smolyak: at most ``C(2p + level, level)``,
    the sum over ``|k| ≤ level`` of ``Π_d (k_d + 1)`` (an upper bound).

    Parameters
    ----------
    problem : Problem
    level : int
    sparse : bool

    Returns
    -------
    tuple of (int, str)
        The count and a text for messages.
    """
    p = len(problem.germs)
    if not p:
        return 1, "1"
    if sparse:
        count = math.comb(2 * p + level, level)
        return count, f"at most {count:,}" if count < 10**9 else f"at most {float(count):.3g}"
    points = [min(level, int(cap)) + 1 for cap in problem.caps]
    return math.prod(points), grid_text(points)


def check_collocation(problem, level: int, order: int, sparse: bool, batch: int, snapshots: int) -> None:
    """Refuse a collocation run before its grid and basis are built.

    Parameters
    ----------
    problem : Problem
    level : int
        Quadrature level.
    order : int
        Total degree of the basis the runs are projected onto.
    sparse : bool
        Smolyak instead of a tensor grid.
    batch : int
        Nodes run together.
    snapshots : int
        Snapshots stored.

    Raises
    ------
    SSPHError
        For a negative level or order, a grid above :data:`~ssph_core.stochastic.basis.MAX_GRID_NODES`
        nodes, or an estimate above the memory limit.
    """
    for what, value in (("level", level), ("order", order)):
        if not 0 <= value <= MAX_ORDER:
            raise SSPHError(f"collocation {what} = {value}: must be in 0 … {MAX_ORDER}; give a {what} "
                            f"(or stochastic.order) in that range")
    name, p = problem.scene.name, len(problem.germs)
    nodes, text = collocation_size(problem, level, sparse)
    knobs = "the level, stochastic.order, the number of random inputs (KL modes) or particles.n — or use Monte Carlo"
    if nodes > MAX_GRID_NODES:
        raise SSPHError(f"collocation of {name!r} at level {level} needs {text} nodes over {p} germs, more than "
                        f"the limit of {MAX_GRID_NODES:.3g}; lower {knobs}")
    size = set_size(problem, order)
    f, n = len(problem.fields), problem.particles.n
    check_memory(8 * nodes * (2 * p + 10) + 8 * min(batch, nodes) * size
                 + state_bytes(f, n, min(batch, nodes), snapshots) + 8 * f * n * snapshots * (size + 2),
                 f"collocation of {name!r} on {text} nodes over {p} germs (P = {size:,})", knobs)
