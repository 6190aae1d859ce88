"""Stable time steps from the spectrum of the Galerkin-coupled operator.

The semi-discrete system ``dU/dt = R(U)`` is linearised at the initial state:
``J v ≈ (R(U0 + ε v) − R(U0)) / ε`` (exact for linear terms).  Its
largest-magnitude, largest-imaginary and largest-real eigenvalues λ_k
(ARPACK; all of them for small systems) carry what limits the step: the
advective speeds (for a random speed, the Gauss nodes of the coupling
matrix times the SPH derivative's spectrum — they grow with the order),
the viscous limit (the Laplacian times the viscosity coupling) and, for
nonlinear terms, the Jacobian of the products.

An integrator is judged by its amplification ``R(z)`` on ``u' = λu``
(measured by calling its step function, so plugin integrators work too).  A
step dt is accepted when the fastest modes grow by at most ``growth`` over the
whole run, ``max_k |R(λ_k dt)|^(T/dt) ≤ growth``; this also covers Heun's
weak instability on the imaginary axis (``|1 + iy + (iy)²/2| > 1``).  The
largest accepted dt is found by bisection.

A diffusion term with a diffusivity that can be negative makes the operator
itself unstable (growing modes at any step); :func:`diffusion_limit` and
:func:`stability_report` refuse it first
(:meth:`~.algebra.Algebra.check_diffusion`), or the report records it.
"""
from __future__ import annotations

import numba
import numpy as np
import scipy.sparse.linalg as spla

from ..contract.terms import Laplacian
from ..errors import SceneError
from .blas import one_blas_thread
from .coefficients import RandomCoefficient
from .rhs import build_rhs, warm_up


def amplification(step, z: np.ndarray) -> np.ndarray:
    """``R(z)``: one step of size 1 of the integrator on ``u' = z u`` from u = 1.

    Parameters
    ----------
    step : callable
        The integrator, ``step(rhs, t, u, dt) -> u_new``.
    z : array_like
        Complex values ``λ dt``.

    Returns
    -------
    numpy.ndarray
        ``R(z)``, complex, of the shape of ``z``.
    """
    z = np.asarray(z, complex)
    return step(lambda t, u: z * u, 0.0, np.ones_like(z), 1.0)


def jacobian_spectrum(rhs, u0: np.ndarray, k: int = 8, seed: int = 0) -> np.ndarray:
    """Largest-magnitude eigenvalues of the Jacobian of ``rhs`` at ``u0`` (finite differences).

    Parameters
    ----------
    rhs : callable
        ``rhs(t, u) -> du/dt``.
    u0 : numpy.ndarray
        The state to linearise at.
    k : int
        Eigenvalues per ARPACK search (largest magnitude, imaginary part and real part).
    seed : int
        Seed of ARPACK's start vector.

    Returns
    -------
    numpy.ndarray
        Complex eigenvalues: all of them for up to 400 unknowns, else those ARPACK found.
    """
    shape, n = u0.shape, u0.size
    r0 = rhs(0.0, u0)
    scale = max(1.0, float(np.abs(u0).max()))

    def matvec(v):
        v = np.real(np.asarray(v)).reshape(shape)
        norm = float(np.linalg.norm(v))
        if norm == 0.0:
            return np.zeros(n)
        eps = 1e-7 * scale / norm
        return ((rhs(0.0, u0 + eps * v) - r0) / eps).ravel()

    if n <= 400:       # small systems: the dense Jacobian, all eigenvalues
        jac = np.column_stack([matvec(e) for e in np.eye(n)])
        return np.linalg.eigvals(jac)
    op = spla.LinearOperator((n, n), matvec=matvec, dtype=float)
    v0 = np.random.default_rng(seed).normal(size=n)
    k = min(k, n - 2)
    found = []
    for which in ("LM", "LI", "LR"):   # fastest modes, most oscillatory, least damped
        try:
            found.append(spla.eigs(op, k=k, which=which, v0=v0, tol=1e-4, maxiter=max(300, 20 * k),
                                   return_eigenvectors=False))
        except spla.ArpackNoConvergence as exc:
            found.append(exc.eigenvalues)
    return np.concatenate(found)


def max_stable_dt(eigenvalues: np.ndarray, step, t_end: float, growth: float = 10.0) -> float:
    """Largest dt of the stable interval ``(0, dt]`` of ``max_k |R(λ_k dt)|^(t_end/dt) ≤ growth`` (0 if none).

    The search climbs from a tiny step by doubling and then bisects, so it
    returns the first stability boundary: a huge step that happens to damp
    everything (the set of passing steps need not be an interval) is not
    taken.  0 means that even tiny steps fail, i.e. the linearised problem
    itself grows more than ``growth``× over the run (``Re λ · t_end >
    log growth``: a steepening inviscid profile).

    Parameters
    ----------
    eigenvalues : array_like
        The λ_k, complex.
    step : callable
        The integrator.
    t_end : float
        Length of the run.
    growth : float
        Allowed amplification over the run.

    Returns
    -------
    float
        The largest stable step, at most ``t_end`` (also without eigenvalues); 0 if none.
    """
    lam = np.asarray(eigenvalues, complex)
    if lam.size == 0 or np.abs(lam).max() == 0:
        return float(t_end)

    def ok(dt):
        r = np.abs(amplification(step, lam * dt))
        return float(np.ceil(t_end / dt - 1e-9) * np.log(max(float(r.max()), 1e-300))) <= np.log(growth)

    dt = float(t_end) * 2.0 ** -40
    if not ok(dt):
        return 0.0
    while True:
        nxt = min(2.0 * dt, float(t_end))
        if nxt == dt:
            return float(t_end)
        if not ok(nxt):
            lo, hi = dt, nxt
            break
        dt = nxt
    for _ in range(40):             # bisection in log space
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return float(lo)


def estimate(problem, algebra, u0: np.ndarray, growth: float = 10.0) -> dict:
    """Stability figures for a problem, an algebra and its initial state.

    Parameters
    ----------
    problem : Problem
        Supplies the scene's integrator and ``time`` table.
    algebra : Algebra
        Galerkin or sample algebra of the state.
    u0 : numpy.ndarray
        The initial state, where the right-hand side is linearised.
    growth : float
        Allowed growth of the fastest mode over the run.

    Returns
    -------
    dict
        ``integrator``, ``dt_max`` (see :func:`max_stable_dt`), ``growth_allowed``,
        ``largest_eigenvalue`` ([re, im]), ``max_real_part`` and ``eigenvalues_computed``.
    """
    tim = problem.scene.data["time"]
    rhs = build_rhs(problem, algebra)
    lam = jacobian_spectrum(rhs, u0)
    dt_max = max_stable_dt(lam, problem.integrator, tim["t_end"], growth)
    limiting = complex(lam[np.argmax(np.abs(lam))]) if lam.size else 0j
    return {"integrator": tim["integrator"], "dt_max": dt_max, "growth_allowed": growth,
            "largest_eigenvalue": [limiting.real, limiting.imag],
            "max_real_part": float(np.max(lam.real)) if lam.size else 0.0,   # of the computed ones
            "eigenvalues_computed": int(lam.size)}


def remedies(problem, algebra, step: float | None = None, shorter: bool = False) -> str:
    """What to try against an instability the step size does not explain (a phrase: "a lower order, … or …").

    Parameters
    ----------
    problem : Problem
        Its terms name the numerical viscosity (the parameters of terms with a Laplacian).
    algebra : Algebra
        A Galerkin one (with a ``basis``) adds a lower stochastic order.
    step : float, optional
        The scene's step that failed: half of it is suggested.
    shorter : bool
        Add a shorter ``time.t_end`` (growth over the run is what the criterion bounds).

    Returns
    -------
    str
    """
    viscous = sorted({name for terms in problem.terms.values() for t in terms
                      if any(isinstance(f, Laplacian) for f in t.factors) for name in t.params})
    out = []
    basis = getattr(algebra, "basis", None)
    if basis is not None and basis.size > 1:      # first: a truncated chaos through shocks is the usual cause
        out.append(f"a lower stochastic.order (now {int(basis.indices.sum(axis=1).max())})")
    out.append(f"a stabilisation (the numerical viscosity: {', '.join(f'parameters.{n}' for n in viscous)})"
               if viscous else "a stabilisation (a numerical viscosity, which this operator does not declare)")
    if step:
        out.append(f"a smaller step (time.dt = {step / 2:.3g}, half the one that failed)")
    if shorter:
        out.append("a shorter time.t_end")
    return ", ".join(out[:-1]) + f" or {out[-1]}" if len(out) > 1 else out[0]


def coupling_speeds(problem, basis) -> dict:
    """Largest |eigenvalue| of each random coefficient's Galerkin matrix (e.g. the Gauss nodes of c).

    Parameters
    ----------
    problem : Problem
        Whose random coefficients are coupled.
    basis : Basis
        The PC basis of the Galerkin matrices.

    Returns
    -------
    dict
        Coefficient name to ``{"min": float, "max": float}``, the extreme eigenvalues.
    """
    out = {}
    for name, c in problem.coefficients.items():
        if isinstance(c, RandomCoefficient):
            mat = basis.coupling_matrix(lambda values, e=c.expr: e(**values), c.dims)
            eig = np.linalg.eigvalsh(0.5 * (mat + mat.T))
            out[name] = {"min": float(eig.min()), "max": float(eig.max())}
    return out


def stability_report(scene, refuse: bool = True) -> dict:
    """Predicted largest stable step vs the scene's, from the Galerkin-coupled operator's spectrum.

    Parameters
    ----------
    scene : Scene
        A loaded scene, at its own ``stochastic.order``.
    refuse : bool
        Raise the SceneError of a diffusion term whose diffusivity can be negative
        (:meth:`~.algebra.Algebra.check_diffusion`) before the spectrum is computed, as a run
        does; False computes the spectrum anyway and records the error as ``refused``.

    Returns
    -------
    dict
        The :func:`estimate` figures plus ``scene``, ``dt_scene``, ``basis_size``, ``index_set`` (for
        ``"adaptive"`` the basis is the total-degree set of ``stochastic.order``, the largest the passes
        can reach: each pass runs a subset of it),
        ``coupling_speeds``, ``refused`` (None, or why a run refuses the scene: then no step
        is stable), ``diffusivities`` (the parameters of the diffusion terms), ``remedies``
        (what to try where no step is stable, :func:`remedies`) and ``stable_at_scene_dt``
        (None for ``time.dt = "auto"``).

    Raises
    ------
    SceneError
        When the scene's problem cannot be built, a positive parameter is not positive
        definite, or (with ``refuse``) a diffusion term's diffusivity can be negative.
    """
    from .algebra import GalerkinAlgebra
    from .problem import Problem
    problem = Problem(scene)
    basis = problem.basis()
    algebra = GalerkinAlgebra(problem, basis)
    warm_up(problem, algebra)            # the coefficients' own checks (a positive parameter) first
    refused = None
    try:
        algebra.check_diffusion()
    except SceneError as exc:
        if refuse:
            raise
        refused = str(exc)
    u0 = np.stack([algebra.initial(f) for f in problem.fields])
    est = estimate(problem, algebra, u0)
    dt = scene.data["time"]["dt"]
    est.update(scene=scene.name, dt_scene=dt, basis_size=basis.size, index_set=scene.data["stochastic"]["index_set"],
               coupling_speeds=coupling_speeds(problem, basis),
               refused=refused, diffusivities=sorted({n for terms in problem.terms.values() for term in terms
                                                      if term.is_diffusion for n in term.params}),
               remedies=remedies(problem, algebra, shorter=True),
               stable_at_scene_dt=None if dt == "auto" else bool(refused is None and dt <= est["dt_max"]))
    return est


def laplacian_radius(problem) -> float:
    """Spectral radius of the scene's SPH Laplacian (ARPACK, cached on the problem).

    Parameters
    ----------
    problem : Problem
        Its operator cache keeps the result.

    Returns
    -------
    float
        ``ρ(L)``, the largest |eigenvalue| of the Laplacian of the first field.
    """
    return problem.operators.memo("laplacian_radius", lambda: _laplacian_radius(problem.operators,
                                                                                problem.fields[:1]))


def _laplacian_radius(ops, fields) -> float:
    """:func:`laplacian_radius` computed (ARPACK for large systems, dense eigenvalues for small)."""
    factor = Laplacian(fields)
    parts = ops.laplacian_parts(factor)
    if parts is None:
        mat = getattr(ops.derivative_matrix(factor), "interior", ops.derivative_matrix(factor))
    else:            # gradient twice as the two steps the right-hand side applies, no product matrix
        inner = [getattr(g, "interior", g) for g in ops.gradient()]
        outer = [op.matrix for _, op in parts]
        n = ops.particles.n
        mat = spla.LinearOperator((n, n), dtype=float,
                                  matvec=lambda v: sum(o @ (g @ v) for o, g in zip(outer, inner)))
        if n <= 400:
            mat = sum((o @ g for o, g in zip(outer, inner))).tocsr()
    return spectral_radius(mat)[0]


def gershgorin_bound(indptr: np.ndarray, data: np.ndarray) -> float:
    """``max_i Σ_j |A_ij|`` of a CSR matrix (its arrays): an upper bound of the spectral radius (Gershgorin).

    One pass over the values (~0.3 ms at 128², against ~5–10 ms for an ARPACK estimate); a 2-D
    Brookshaw Laplacian on the lattice has it 1.68 ρ(L) (128²).
    """
    return float(_largest_row_sum(np.asarray(indptr, np.int64), np.asarray(data, np.float64)).max(initial=0.0))


@numba.njit(cache=True, parallel=True)
def _largest_row_sum(indptr, data):
    """Per chunk of rows the largest ``Σ_j |A_ij|``."""
    n = indptr.size - 1
    chunks = 64
    best = np.zeros(chunks)
    size = (n + chunks - 1) // chunks
    for c in numba.prange(chunks):
        for i in range(c * size, min(n, (c + 1) * size)):
            s = 0.0
            for e in range(indptr[i], indptr[i + 1]):
                s += abs(data[e])
            best[c] = max(best[c], s)
    return best


def spectral_radius(mat, v0: np.ndarray | None = None, ncv: int | None = None) -> tuple[float, np.ndarray | None]:
    """The largest |eigenvalue| of a square operator: dense eigenvalues up to 400 rows, else ARPACK (tolerance 1e-3).

    Parameters
    ----------
    mat : sparse matrix or LinearOperator (a matrix with ``toarray`` up to 400 rows)
    v0 : ndarray, optional
        A start vector (e.g. the last estimate's eigenvector, when the operator changes slowly): the
        eigenvector is then returned too, and a start that does not converge is retried from the
        default one.  Default: a fixed random vector (deterministic across processes), no eigenvector.
    ncv : int, optional
        ARPACK's number of Krylov vectors (a warm start needs few).

    Returns
    -------
    rho : float
    vector : ndarray or None
        The eigenvector's real part, with ``v0`` and more than 400 rows.
    """
    n = mat.shape[0]
    if n <= 400:
        return float(np.abs(np.linalg.eigvals(mat.toarray())).max()), None
    start = np.random.default_rng(0).standard_normal(n) if v0 is None else v0
    try:
        with one_blas_thread():
            out = spla.eigs(mat, k=1, which="LM", v0=start, return_eigenvectors=v0 is not None, tol=1e-3,
                            maxiter=5000, ncv=ncv)
    except spla.ArpackNoConvergence:
        if v0 is None:
            raise
        return spectral_radius(mat, np.random.default_rng(0).standard_normal(n))
    if v0 is None:
        return float(np.abs(out).max()), None
    lam, vec = out
    return float(np.abs(lam).max()), np.ascontiguousarray(vec[:, 0].real)


def diffusion_limit(problem, algebra) -> dict | None:
    """The largest stable step the diffusion terms allow, from bounds (cheap; None if no such term).

    A diffusion term is ``a · Δ(field)``; its Galerkin-coupled eigenvalues lie
    in ``[−ρ(L) a_max, 0]`` with ρ(L) the Laplacian's spectral radius and
    a_max the largest eigenvalue of ``E[a Φ_i Φ_j]`` over the particles (for
    samples: the largest value), so the integrator must be stable at
    ``z = −ρ(L) a_max dt`` (Heun: ``dt ≤ 2 / (ρ a_max)``).

    Parameters
    ----------
    problem : Problem
        Its terms say which are diffusion terms.
    algebra : Algebra
        Bounds the coefficients (``coefficient_bound``).

    Returns
    -------
    dict or None
        ``dt_max``, ``rate`` (ρ(L) a_max), ``laplacian_radius`` and ``largest_diffusivity``;
        None without diffusion terms.

    Raises
    ------
    SceneError
        For a diffusion term whose diffusivity can be negative (the bound would mean
        nothing: :meth:`~.algebra.Algebra.check_diffusion`).
    """
    algebra.check_diffusion()
    rates = []
    for f, terms in problem.terms.items():
        rate = 0.0
        for term in terms:
            if term.is_diffusion:
                a = abs(term.constant)
                for name in term.params:
                    a *= algebra.coefficient_bound(name)
                rate += a
        if rate > 0:
            rates.append(rate)
    if not rates:
        return None
    return limit_at(problem, laplacian_radius(problem), max(rates))


def limit_at(problem, radius: float, diffusivity: float) -> dict:
    """The diffusion limit (as :func:`diffusion_limit` returns it) of a Laplacian's spectral radius and a diffusivity bound."""
    rate = radius * diffusivity
    dt_max = max_stable_dt(np.array([-rate]), problem.integrator, problem.scene.data["time"]["t_end"])
    return {"dt_max": dt_max, "rate": rate, "laplacian_radius": radius, "largest_diffusivity": diffusivity}
